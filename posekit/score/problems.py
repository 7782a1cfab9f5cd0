"""Problems of one input, collected and raised together as one
:class:`~posekit.errors.PosekitError`, one line each."""

from __future__ import annotations

from posekit.errors import PosekitError

#: problems listed per file before "... and N more"
MAX_PROBLEMS = 20
#: a problem line is cut to this many characters
MAX_LINE = 300


class Problems:
    """One line per problem of one input, raised together."""

    def __init__(self, heading: str) -> None:
        self.heading = heading
        self.lines: list[str] = []

    def add(self, line: str) -> None:
        if len(line) > MAX_LINE:  # keep both ends: where it is and what is wrong
            line = f"{line[: MAX_LINE - 100]} … {line[-97:]}"
        self.lines.append(line)

    def raise_if_any(self) -> None:
        if not self.lines:
            return
        shown = [f"  {line}" for line in self.lines[:MAX_PROBLEMS]]
        if len(self.lines) > MAX_PROBLEMS:
            shown.append(f"  ... and {len(self.lines) - MAX_PROBLEMS} more")
        raise PosekitError("\n".join([self.heading, *shown]))


def plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"
