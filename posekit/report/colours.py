"""One colour per dropout rule and per corruption family, in every figure.

A family's levels are shades of its colour, lighter for lower levels. The families of the
reference study have the colours of :data:`FAMILY_COLOURS`; every other name a registered
family writes (:func:`posekit.corruption.known_names`) gets one of Matplotlib's ``tab20b``
colours by its place in that list, so it has the same colour in every figure. Matplotlib's
colour conversions are imported when colours are computed, not with the package.
"""

from __future__ import annotations

from posekit.condition import Condition
from posekit.report.formatting import level

__all__ = ["RULE_COLOURS", "FAMILY_COLOURS", "SPARE_COLOURS", "condition_colours", "family_colour"]

#: One colour per dropout rule, in every figure.
RULE_COLOURS = {"zero": "#d62728", "masked": "#1f77b4", "hold": "#2ca02c"}
#: One colour per corruption family; a family's lower levels are lighter shades of it.
FAMILY_COLOURS = {
    "clean": "#3b3b3b",
    "jitter": "#9467bd",
    "confidence": "#7f7f7f",
    "dropout-zero": RULE_COLOURS["zero"],
    "dropout-masked": RULE_COLOURS["masked"],
    "dropout-hold": RULE_COLOURS["hold"],
    "burst-zero": "#ff7f0e",
    "burst-masked": "#17becf",
    "burst-hold": "#bcbd22",
    "bias-feet": "#8c564b",
    "bias-arms": "#e377c2",
}
#: colours for conditions that are no registered name (compositions), in order of appearance
SPARE_COLOURS = ("#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94")


def family_colour(name: str) -> str | None:
    """The colour of a registered family's name (``dropout-zero``, ``swap``), ``None`` for
    any other text."""
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    from posekit.corruption import known_names

    if name in FAMILY_COLOURS:
        return FAMILY_COLOURS[name]
    others = [n for n in known_names() if n not in FAMILY_COLOURS]
    if name not in others:
        return None
    palette = colormaps["tab20b"]
    return to_hex(palette(others.index(name) % palette.N))


def condition_colours(conditions: list[Condition]) -> dict[str, str]:
    """A colour per condition: its family's colour, lighter for a family's lower levels.

    :param conditions: the conditions (duplicates are fine)
    :return: a hex colour per condition's text form
    """
    import numpy as np
    from matplotlib.colors import to_hex, to_rgb

    families: dict[str, list[Condition]] = {}
    for c in {c.text(): c for c in conditions}.values():
        families.setdefault(c.family, []).append(c)
    spare = iter(SPARE_COLOURS * (1 + len(families)))
    colours = {}
    for name, members in sorted(families.items()):
        base = np.array(to_rgb(family_colour(name) or next(spare)))
        members = sorted(members, key=level)
        for rank, c in enumerate(members):
            lighten = 0.55 * (len(members) - 1 - rank) / max(1, len(members) - 1)
            colours[c.text()] = to_hex(tuple(base + (1 - base) * lighten))
    return colours
