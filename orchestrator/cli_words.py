"""The command line's words as argparse should read them, and the problems in them that
argparse would stop at one at a time, or not see at all.

``read_words(parser, words)`` gives (the words for argparse, [(option, problem)]):

- an option that takes a value, given none (last, or before another option), is left out
  and said ("--stop-time: expected a value, SECONDS");
- ``KEY = VALUE`` typed with spaces after an option of KEY=VALUE items is left out and said;
- an option that takes one value, given twice with two, is said (argparse would keep the
  last alone);
- a negative number after an option that takes one value is that value ('-1e-3' and
  '-2 ms', which argparse takes for options);
- a scenario or archive file among an option's several values ('--plot plant.x1 mine.toml')
  is one of the command's positional arguments, which argparse would take for one more
  value: it goes where those typed end, in order.

The problems are said with every other problem of the command's input (``cli``), not as
argparse's first and only error. argparse's own reading of a word as an option or a value
is followed (``option_like``).
"""
from __future__ import annotations

import argparse
import re

_NEGATIVE = re.compile(r"^-\d+$|^-\d*\.\d+$")     # what argparse takes for a negative number
_SIGNED = re.compile(r"^-\.?\d")                  # a negative number all the same ('-1e-3', '-2 ms')
SCENARIO_SUFFIXES = (".toml", ".ssp", ".ssd")


def option_like(word: str) -> bool:
    """Whether argparse takes ``word`` for an option, not a value: '-' and more, no space,
    not a negative number ('-' alone and '-x y' are values)."""
    return word.startswith("-") and len(word) > 1 and " " not in word and not _NEGATIVE.match(word)


def read_words(parser: argparse.ArgumentParser, words: list) -> tuple:
    """(``words`` as argparse should read them, [(option as typed, problem)]): module docstring."""
    sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    command = next((w for w in words if sub is not None and w in sub.choices), None)
    if command is None:
        return words, []
    takes = {o: a for a in sub.choices[command]._actions if a.option_strings and a.nargs in (None, "+")
             and isinstance(a, (argparse._StoreAction, argparse._AppendAction)) for o in a.option_strings}
    start = words.index(command) + 1
    positional = any(not a.option_strings for a in sub.choices[command]._actions)
    reader = _Reader(takes, words[start:], positional)
    reader.read()
    # the files among an option's values go where the positional arguments typed end, in order:
    # 'export-ssp mine.toml --output-variables plant.* out.ssp' reads out.ssp as the archive
    at = reader.after_bare
    return words[:start] + reader.kept[:at] + reader.moved + reader.kept[at:], reader.problems + reader.repeated()


class _Reader:
    """One pass over the words after the command's name."""

    def __init__(self, takes: dict, rest: list, positional: bool):
        self.takes, self.rest, self.i, self.positional = takes, rest, 0, positional
        self.kept, self.problems, self.given = [], [], {}
        self.moved = []             # files among an option's values, for a command that takes positional arguments
        self.after_bare = 0         # where in ``kept`` the last word that is no option's value ends
        self.many = False           # the words being read are the values of an option that takes several

    def read(self) -> None:
        while self.i < len(self.rest):
            word = self.rest[self.i]
            self.i += 1
            if word == "--":                   # what follows is argparse's to read as values
                self.kept += self.rest[self.i - 1:]
                return
            if word in self.takes or word.partition("=")[0] in self.takes and "=" in word:
                self._option(word)
                continue
            self.many = self.many and not option_like(word)
            if self.many and self.positional and word.lower().endswith(SCENARIO_SUFFIXES):
                self.moved.append(word)
            else:
                self.kept.append(word)
                if not self.many and not option_like(word):      # a positional argument
                    self.after_bare = len(self.kept)

    def _option(self, word: str) -> None:
        """An option and its value: ``--opt VALUE`` or ``--opt=VALUE``."""
        if "=" in word and word not in self.takes:
            word, _, value = word.partition("=")
            if not self._spaced(word, self.takes[word], value):
                self._took(word, self.takes[word], value, [f"{word}={value}"])
            return
        action = self.takes[word]
        value = self.rest[self.i] if self.i < len(self.rest) else None
        if value is None or option_like(value) and not (action.nargs is None and _SIGNED.match(value)):
            self.problems.append((word, f"expected a value, {action.metavar or action.dest.upper()}"))
            return
        self.i += 1
        if self._spaced(word, action, value):
            return
        self._took(word, action, value, [f"{word}={value}"] if option_like(value) else [word, value])

    def _took(self, word: str, action, value: str, typed: list) -> None:
        self.many = action.nargs == "+"
        self.kept += typed
        if isinstance(action, argparse._StoreAction) and action.nargs is None:
            self.given.setdefault(word, []).append(value)

    def _spaced(self, word: str, action, value: str) -> bool:
        """Whether ``KEY = VALUE`` (or ``KEY= VALUE``, ``KEY =VALUE``) was typed after an
        option of KEY=VALUE items: said, and its words left out."""
        if "=" not in (action.metavar or ""):
            return False
        after = self.rest[self.i:self.i + 2]
        if value.endswith("=") and after and not option_like(after[0]):
            spaced = after[:1]                                      # 'KEY= VALUE'
        elif after and after[0] == "=":
            spaced = after[:2] if len(after) > 1 and not option_like(after[1]) else after[:1]     # 'KEY = VALUE'
        elif after and after[0].startswith("="):
            spaced = after[:1]                                      # 'KEY =VALUE'
        else:
            return False
        self.problems.append((f"{word} {value} {' '.join(spaced)}", "KEY=VALUE is one word: no spaces around '='"))
        self.i += len(spaced)
        return True

    def repeated(self) -> list:
        """(option, problem) of an option that takes one value, given it twice with two."""
        return [(word, f"given more than once ({', '.join(dict.fromkeys(values))}): give it once")
                for word, values in self.given.items() if len(set(values)) > 1]
