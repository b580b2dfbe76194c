"""
Read YAML that a user hands in: model configurations, estimator settings, metadata texts.

One loader for every YAML the package reads, hardened against hostile
files: a size limit (checked before reading), a budget of nodes counted
with every alias expanded (an alias bomb is refused after one linear pass
over its events, before anything is built), a nesting-depth limit,
integers of more digits than any setting needs refused (no OverflowError
later), and error messages that quote values cut to a readable length
(:func:`short_repr`). Only the safe tags are constructed.
"""

from __future__ import annotations

import os
from pathlib import Path
import reprlib

from aerostate_ros.errors import AerostateError
from aerostate_ros.output_files import note_input
import yaml

# A model configuration is a few kB, a fitted one with its identification block a few tens.
MAX_BYTES = 2 * 1024 * 1024
# Nodes (scalars, sequences, mappings) with every alias expanded: a table of a few hundred
# angles times a dozen coefficients is some thousands.
MAX_NODES = 200_000
MAX_DEPTH = 64
# int64 has 19 digits; an integer with more is no count, seed or id the package reads.
MAX_INTEGER_DIGITS = 20
MESSAGE_VALUE_CHARS = 80

_SafeLoader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
_INT_TAG = 'tag:yaml.org,2002:int'


def _short_repr_engine() -> reprlib.Repr:
    engine = reprlib.Repr()
    engine.maxlevel = 3
    engine.maxdict = engine.maxlist = engine.maxtuple = engine.maxset = 6
    engine.maxstring = engine.maxother = MESSAGE_VALUE_CHARS
    engine.maxlong = 40
    return engine


_REPR = _short_repr_engine()


def short_repr(value, limit: int = MESSAGE_VALUE_CHARS) -> str:
    """``repr(value)`` cut to about ``limit`` characters (nested values elided, not built)."""
    text = _REPR.repr(value)
    return text if len(text) <= limit else text[:limit - 3] + '...'


def truncate(text, limit: int = 400) -> str:
    """``text`` on one line, cut to ``limit`` characters."""
    text = str(text)
    head = ' '.join(text[:2 * limit].split())
    if len(head) <= limit and len(text) <= 2 * limit:
        return head
    return head[:limit] + ' ... (cut)'


class _Loader(_SafeLoader):
    """The safe loader, refusing integers longer than :data:`MAX_INTEGER_DIGITS` digits."""

    def construct_yaml_int(self, node):
        digits = sum(c.isdigit() for c in node.value)
        if digits > MAX_INTEGER_DIGITS:
            raise _Refused(f'integer of {digits} digits at line {node.start_mark.line + 1} '
                           f'is out of range (at most {MAX_INTEGER_DIGITS} digits)')
        return super().construct_yaml_int(node)


_Loader.add_constructor(_INT_TAG, _Loader.construct_yaml_int)


class _Refused(Exception):
    """A document the budget refuses (message without the source)."""


def _check_budget(text: str) -> None:
    """
    Count the nodes of ``text`` with every alias expanded, and its nesting depth.

    One pass over the parser's events: each closed collection knows its
    expanded size, an anchor remembers the size of its node, an alias costs
    that size. Raises _Refused past :data:`MAX_NODES` or :data:`MAX_DEPTH`,
    and for an alias to a node still open (a recursive structure).
    """
    sizes: dict[str, int] = {}
    open_anchors: set[str] = set()
    stack: list[list] = []      # [anchor, size so far] per open collection
    total = 0

    def charge(size: int) -> None:
        nonlocal total
        total += size
        if total > MAX_NODES:
            raise _Refused(f'more than {MAX_NODES} nodes with its aliases expanded '
                           '(an alias bomb?)')
        if stack:
            stack[-1][1] += size

    for event in yaml.parse(text, Loader=_SafeLoader):
        if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            if len(stack) >= MAX_DEPTH:
                raise _Refused(f'nested more than {MAX_DEPTH} levels deep')
            if event.anchor is not None:
                open_anchors.add(event.anchor)
            stack.append([event.anchor, 1])
            total += 1
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            anchor, size = stack.pop()
            if anchor is not None:
                sizes[anchor] = size
                open_anchors.discard(anchor)
            if stack:
                stack[-1][1] += size
        elif isinstance(event, yaml.ScalarEvent):
            if event.anchor is not None:
                sizes[event.anchor] = 1
            charge(1)
        elif isinstance(event, yaml.AliasEvent):
            if event.anchor in open_anchors:
                raise _Refused(f'alias *{short_repr(event.anchor)[1:-1]} refers to a node '
                               'that contains it (a recursive structure)')
            size = sizes.get(event.anchor)
            if size is None:
                raise _Refused(f'alias *{short_repr(event.anchor)[1:-1]} has no anchor')
            charge(size)
    # the collections' own nodes were counted when they opened; their sizes then add to
    # their parents only (above), so the expanded total is what charge() saw


def load_text(text: str, source: str):
    """
    Load the YAML ``text``; AerostateError naming ``source`` when it is refused.

    The budget of :func:`_check_budget` applies, and :data:`MAX_BYTES`.
    """
    if len(text) > MAX_BYTES:
        raise AerostateError(f'{source}: larger than {MAX_BYTES // (1024 * 1024)} MiB; '
                             'not a configuration')
    try:
        _check_budget(text)
        return yaml.load(text, Loader=_Loader)     # noqa: S506 (_Loader is a safe loader)
    except _Refused as exc:
        raise AerostateError(f'{source}: refused: {exc}') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark else ''
        problem = getattr(exc, 'problem', None)
        detail = f': {truncate(problem, 120)}' if problem else ''
        raise AerostateError(f'{source}: not valid YAML{where}{detail}') from None
    except (ValueError, OverflowError, RecursionError) as exc:  # e.g. a timestamp out of range
        raise AerostateError(f'{source}: not valid YAML: {truncate(str(exc), 120)}') from None


def load_file(path, what: str = 'configuration') -> dict:
    """
    Load the top-level mapping of the YAML file ``path`` (an input of the active run).

    AerostateError, one line naming the file, when it is missing, too large,
    not UTF-8, not valid YAML, refused by the budget or not a mapping.
    """
    path = Path(path)
    note_input(path)
    if not path.is_file():
        raise AerostateError(f'{path}: {what} file not found')
    try:
        with open(path, 'rb') as handle:
            size = os.fstat(handle.fileno()).st_size
            if size > MAX_BYTES:
                raise AerostateError(f'{path}: {size} bytes, larger than '
                                     f'{MAX_BYTES // (1024 * 1024)} MiB; not a {what} file')
            data = handle.read(MAX_BYTES + 1)
    except OSError as exc:
        raise AerostateError(f'{path}: cannot read: {exc.strerror or exc}') from None
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise AerostateError(f'{path}: cannot read: not UTF-8 text (byte {exc.start})') from None
    document = load_text(text, str(path))
    if not isinstance(document, dict):
        raise AerostateError(f'{path}: expected a mapping at the top level')
    return document


__all__ = ['MAX_BYTES', 'MAX_DEPTH', 'MAX_NODES', 'load_file', 'load_text', 'short_repr',
           'truncate']
