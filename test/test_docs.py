"""The documentation: the generated parameter page is current, and every link resolves."""

import importlib.util
from pathlib import Path
import re

REPO = Path(__file__).resolve().parent.parent
LINK = re.compile(r'\]\(([^)#\s]+)(#[^)\s]*)?\)')


def _generator():
    spec = importlib.util.spec_from_file_location('doc_generate', REPO / 'doc' / 'generate.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_parameters_page_is_current():
    """doc/parameters.md is what the settings' metadata give (make doc rewrites it)."""
    page = (REPO / 'doc' / 'parameters.md').read_text(encoding='utf-8')
    assert page == _generator().parameters_markdown(), 'doc/parameters.md is stale: make doc'


def test_parameters_page_lists_every_setting():
    from aerostate_ros.estimation.settings import EstimatorSettings
    page = (REPO / 'doc' / 'parameters.md').read_text(encoding='utf-8')
    rows = re.findall(r'^\| `([A-Za-z_0-9]+)` \|', page, re.MULTILINE)
    assert rows == list(EstimatorSettings.keys())


def test_every_relative_link_resolves():
    pages = [REPO / 'README.md', *sorted((REPO / 'doc').glob('*.md'))]
    broken = []
    for page in pages:
        for target, _ in LINK.findall(page.read_text(encoding='utf-8')):
            if '://' in target or target.startswith('mailto:'):
                continue
            if not (page.parent / target).exists():
                broken.append(f'{page.relative_to(REPO)} -> {target}')
    assert broken == []


def test_the_index_links_every_page():
    index = (REPO / 'doc' / 'index.md').read_text(encoding='utf-8')
    linked = {target for target, _ in LINK.findall(index)}
    missing = [p.name for p in sorted((REPO / 'doc').glob('*.md'))
               if p.name != 'index.md' and p.name not in linked]
    assert missing == []


def test_readme_stays_short():
    assert len((REPO / 'README.md').read_text(encoding='utf-8').splitlines()) <= 250


def test_readme_topic_contract_lists_every_input_with_its_type():
    """Every entry of the input registry appears in the README's topic table, with its type."""
    from aerostate_ros import inputs
    readme = (REPO / 'README.md').read_text(encoding='utf-8')
    rows = [line for line in readme.splitlines() if line.startswith('| `')]
    missing = []
    for entry in inputs.INPUTS:
        row = next((r for r in rows if f'`{entry.default_topic}`' in r.split('|')[1]), None)
        if row is None or f'`{entry.type_name}`' not in row:
            missing.append(f'{entry.default_topic} ({entry.type_name})')
    assert missing == []
