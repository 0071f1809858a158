"""The error the detectors raise when a frame shows no mirror."""

from __future__ import annotations

from catamap.util.fileio import InputError


class NoMirrorError(InputError):
    """The frame shows no mirror rim, lens or body (blank, a chessboard, noise, ...)."""
