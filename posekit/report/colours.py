"""One colour per dropout rule and per corruption family, in every figure.

A family's levels are shades of its colour, lighter for lower levels. Matplotlib's colour
conversions are imported when colours are computed, not with the package.
"""

from __future__ import annotations

from posekit.report.formatting import family, level

__all__ = ["RULE_COLOURS", "FAMILY_COLOURS", "SPARE_COLOURS", "condition_colours"]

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
#: colours for families and rules without one of their own
SPARE_COLOURS = ("#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94")


def condition_colours(conditions: list[str]) -> dict[str, str]:
    """A colour per condition: its family's colour, lighter for a family's lower levels.

    :param conditions: condition text forms (duplicates are fine)
    :return: a hex colour per condition
    """
    import numpy as np
    from matplotlib.colors import to_hex, to_rgb

    families: dict[str, list[str]] = {}
    for c in dict.fromkeys(conditions):
        families.setdefault(family(c), []).append(c)
    spare = iter(SPARE_COLOURS * (1 + len(families)))
    colours = {}
    for name, members in sorted(families.items()):
        base = np.array(to_rgb(FAMILY_COLOURS.get(name) or next(spare)))
        members = sorted(members, key=level)
        for rank, c in enumerate(members):
            lighten = 0.55 * (len(members) - 1 - rank) / max(1, len(members) - 1)
            colours[c] = to_hex(tuple(base + (1 - base) * lighten))
    return colours
