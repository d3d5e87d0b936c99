"""Did-you-mean hints for a misspelled key or value, shared by the mission and configuration loaders."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

#: how alike (difflib's ratio, 0..1) a word must be to a choice to be offered: 'verison' ~ 'version' is 0.86,
#: 'waypiont' ~ 'waypoint' 0.88; unrelated words stay well below
CUTOFF = 0.6


def did_you_mean(word: object, choices: Iterable[object]) -> str:
    """``" (did you mean 'x'?)"`` for the choice closest to ``word``, or ``""`` when none is close (or ``word``
    is not text): ready to append to an error message."""
    if not isinstance(word, str):
        return ""
    names = [str(c) for c in choices]
    lowered = {n.lower(): n for n in names}
    if word.lower() in lowered and lowered[word.lower()] != word:  # only the case differs
        return f" (did you mean '{lowered[word.lower()]}'?)"
    close = difflib.get_close_matches(word.lower(), list(lowered), n=1, cutoff=CUTOFF)
    return f" (did you mean '{lowered[close[0]]}'?)" if close else ""
