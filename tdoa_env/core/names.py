"""One message for a name that is not among the known ones, with Gymnasium's "did you mean"."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = ["closest", "unknown_name"]


def closest(name: str, known: Iterable[str]) -> str | None:
    """The known name nearest ``name`` (difflib's ratio >= 0.6, as Gymnasium's registry uses;
    case ignored), or None."""
    known = list(known)
    lower = {k.lower(): k for k in known}
    hit = difflib.get_close_matches(str(name).lower(), list(lower), n=1, cutoff=0.6)
    return lower[hit[0]] if hit else None


def unknown_name(kind: str, name: object, known: Iterable[str], tail: str = "", listing: bool = True,
                 where: str = "") -> str:
    """``unknown KIND 'NAME'WHERE; did you mean 'X'? known: A, B, ...TAIL`` (no "did you mean"
    when nothing is close; ``listing=False`` leaves the known names out, for long lists): the
    message of every unknown method, preset, task id and scenario key."""
    known = list(known)
    near = closest(str(name), known)
    msg = f"unknown {kind} {name!r}{where}"
    if near is not None:
        msg += f"; did you mean {near!r}?"
    if listing:
        msg += ("; " if near is None else " ") + f"known: {', '.join(known)}"
    return msg + tail
