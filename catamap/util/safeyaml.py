"""Bounded YAML: the one parser of every YAML file catamap reads
(calibrations, scenes, fields, mirror tables).

``yaml.safe_load`` builds no objects, but it still follows aliases (a
900-byte "billion laughs" file expands to gigabytes) and recurses once per
nesting level (100 000 ``[`` end in ``RecursionError``).  This loader refuses
aliases outright (no catamap file needs them), refuses nesting deeper than
:data:`MAX_DEPTH` and texts longer than :data:`MAX_TEXT_CHARS`, each with a
:class:`YAMLLimitError` (a ``yaml.YAMLError``, so callers that already turn
YAML errors into their own one-line error need nothing new).
"""

from __future__ import annotations

import yaml

# Why: a calibration nests 4 levels (tabulated table: [[r, sag], ...] in a
# section); a field or scene at most 6; 32 leaves room and stays far below
# Python's recursion limit.
MAX_DEPTH = 32
# Why: the largest real document (a tabulated mirror of 2000 rows) is about
# 60 kB; 8 MB is generous and parses in well under a second.
MAX_TEXT_CHARS = 8 * 1024 * 1024


class YAMLLimitError(yaml.YAMLError):
    """A YAML text past one of this module's limits (aliases, depth, size),
    or invalid YAML, with a one-line message."""


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader without aliases and with a nesting bound."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise YAMLLimitError(f"aliases (*name) are not accepted, line {mark.line + 1}")
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise YAMLLimitError(f"nested deeper than {MAX_DEPTH} levels, line {mark.line + 1}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def load_bounded(text: str) -> object:
    """Parse one YAML document within this module's limits.

    Parameters
    ----------
    text : str
        The document.

    Returns
    -------
    The parsed value (dicts, lists, str, int, float, bool, None, dates).

    Raises
    ------
    yaml.YAMLError
        Invalid YAML, or :class:`YAMLLimitError` past a limit.
    """
    if len(text) > MAX_TEXT_CHARS:
        raise YAMLLimitError(f"{len(text)} characters is over the limit of {MAX_TEXT_CHARS}")
    loader = _BoundedLoader(text)
    try:
        return loader.get_single_data()
    except RecursionError:  # a scanner or constructor path deeper than the composer's bound
        raise YAMLLimitError(f"nested deeper than {MAX_DEPTH} levels") from None
    except YAMLLimitError:
        raise
    except yaml.YAMLError as exc:
        raise YAMLLimitError(one_line(exc)) from None
    finally:
        loader.dispose()


def one_line(exc: yaml.YAMLError) -> str:
    """A YAML error in one line, without the quoted snippet of the text
    (which would echo the file's content into messages)."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        words = ", ".join(w for w in (exc.context, exc.problem) if w)
        return " ".join(f"{words}{where}".split())
    return " ".join(str(exc).split())
