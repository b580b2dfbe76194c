"""
The package's import graph: no cycle, no upward import, nothing from benchmarks/.

The graph is read from the source (every ``import`` and ``from ... import``,
also inside functions, and ``importlib.import_module`` of a literal name), so
an import that runs only later -- the kind that hides a loop -- counts too, as
does a string that names a module of the package (``importlib.import_module``
of a name from a table).
"""

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
ROOTS = ('aerostate_ros', 'benchmarks')
# Layers that may not import the ones above them: the ROS-free core below the
# node, the replays, the commands and the command line.
UPPER = ('aerostate_ros.ros', 'aerostate_ros.replay', 'aerostate_ros.commands',
         'aerostate_ros.cli')
CORE = ('aerostate_ros.model', 'aerostate_ros.estimation', 'aerostate_ros.identification',
        'aerostate_ros.sim', 'aerostate_ros.bag', 'aerostate_ros.inputs', 'aerostate_ros.wire',
        'aerostate_ros.records', 'aerostate_ros.output_files', 'aerostate_ros.yaml_files',
        'aerostate_ros.errors')
# The bottom floors, each importing only itself and what it names: the plain records, then the
# one codec layer between records and messages.
FLOORS = {
    'aerostate_ros.records': (),
    'aerostate_ros.wire': ('aerostate_ros.records', 'aerostate_ros.errors'),
}
# Converters between records and messages are defined in the codec layer only.
CODEC_LAYER = 'aerostate_ros.wire'
CONVERTER_SUFFIXES = ('_from_cdr', '_to_cdr', '_from_msg', '_to_msg')


def _modules() -> dict:
    """Map every module of the package and of benchmarks/ to its source path."""
    out = {}
    for root in ROOTS:
        for path in sorted((REPO / root).rglob('*.py')):
            parts = list(path.relative_to(REPO).with_suffix('').parts)
            if parts[-1] == '__init__':
                parts.pop()
            out['.'.join(parts)] = path
    return out


def _within(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + '.') for p in prefixes)


def _imports(name: str, path: Path, modules: dict) -> set:
    """Return the modules of ``modules`` that ``name`` imports, anywhere in its source."""
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    found = set()

    def resolve(target: str):
        while target and target not in modules:
            target = target.rpartition('.')[0]
        if target:
            found.add(target)

    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                resolve(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                anchor = package.split('.')[:len(package.split('.')) - node.level + 1]
                base = '.'.join(anchor + ([base] if base else []))
            for alias in node.names:
                full = f'{base}.{alias.name}'
                resolve(full if full in modules else base)
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
              and node.value in modules):
            found.add(node.value)       # a module named in a string: import_module, a table
    found.discard(name)
    return found


def _graph() -> dict:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _cycles(graph: dict) -> list:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read():
    graph = _graph()
    assert 'benchmarks.registry' in graph['benchmarks.model']
    assert 'aerostate_ros.replay.through_node' in graph['aerostate_ros.commands.replay']
    assert any(m.startswith('aerostate_ros.model')
               for m in graph['aerostate_ros.estimation.estimator'])
    assert 'aerostate_ros.estimation.estimator' in graph['aerostate_ros.estimation']


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def test_the_package_never_imports_the_benchmarks():
    graph = _graph()
    offenders = {m: sorted(i for i in imported if _within(i, ('benchmarks',)))
                 for m, imported in graph.items() if _within(m, ('aerostate_ros',))}
    assert {m: i for m, i in offenders.items() if i} == {}


def test_the_core_imports_no_upper_layer():
    graph = _graph()
    offenders = {m: sorted(i for i in imported if _within(i, UPPER))
                 for m, imported in graph.items() if _within(m, CORE)}
    assert {m: i for m, i in offenders.items() if i} == {}


def test_the_bottom_floors_import_only_what_stands_below():
    graph = _graph()
    offenders = {}
    for floor, below in FLOORS.items():
        for module, imported in graph.items():
            if _within(module, (floor,)):
                wrong = sorted(i for i in imported if not _within(i, (floor,) + below))
                if wrong:
                    offenders[module] = wrong
    assert offenders == {}


def _converters(path: Path) -> list:
    return [node.name for node in ast.walk(ast.parse(path.read_text(encoding='utf-8')))
            if isinstance(node, ast.FunctionDef) and node.name.endswith(CONVERTER_SUFFIXES)]


def test_message_converters_live_in_the_codec_layer_only():
    modules = _modules()
    assert _converters(modules['aerostate_ros.wire.cdr'])       # the scan finds them
    outside = {m: _converters(p) for m, p in modules.items() if not _within(m, (CODEC_LAYER,))}
    assert {m: names for m, names in outside.items() if names} == {}


def test_a_cycle_is_found():
    graph = {'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}
    assert _cycles(graph) == [['a', 'b', 'c']]


def test_test_modules_that_start_nodes_are_marked_ros_by_conftest():
    """`make test-fast` (-m 'not ros ...') starts no DDS: conftest marks such modules."""
    import importlib

    from conftest import starts_nodes
    assert starts_nodes(importlib.import_module('test_ros_node'))
    assert not starts_nodes(importlib.import_module('test_bag_io'))      # serialization only
    assert not starts_nodes(importlib.import_module('test_model_config'))
