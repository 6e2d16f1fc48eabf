"""The closest of some known names to a misspelt one, for the hints of every message."""
from __future__ import annotations


def closest(name: str, candidates) -> str:
    """' (did you mean 'x'?)' for the closest candidate, or ''.

    A candidate that extends the name ('x1' -> 'x1_start') comes first; otherwise the most
    similar (difflib's ratio, at least 0.5), and among equally similar ones the one of the
    same length, then the earlier ('xl' -> 'x1', not 'x2')."""
    import difflib           # here: only a misspelt name pays for the import
    name, cands = str(name), [str(c) for c in candidates]
    longer = [c for c in cands if len(name) >= 2 and c.startswith(name + "_")]
    if longer:
        return f" (did you mean '{min(longer, key=len)}'?)"
    pick = None
    for i, c in enumerate(cands):
        score = (difflib.SequenceMatcher(None, name, c).ratio(), len(c) == len(name), -i)
        if score[0] >= 0.5 and (pick is None or score > pick[0]):
            pick = (score, c)
    return f" (did you mean '{pick[1]}'?)" if pick else ""
