"""Reading the YAML documents of fields and scenes: one parse, one error form."""

from __future__ import annotations

from collections.abc import Callable

import yaml

from catamap.util.safeyaml import load_bounded


def parse_yaml(text: str, source: str, error: Callable[[str, str, str], Exception]) -> object:
    """The parsed YAML document of ``text``.

    Parameters
    ----------
    text : str
    source : str
        Where the text came from (a path or ``<string>``), for the error.
    error : callable (source, key, message) -> Exception
        The document type's error class (FieldError, SceneError).

    Returns
    -------
    The document (any YAML value; the caller checks it is a mapping).
    """
    try:
        return load_bounded(text)
    except yaml.YAMLError as exc:
        raise error(source, "<document>", f"not valid YAML ({exc})") from None
