"""How the report writes numbers and conditions.

Numbers are the mean, the sample std over seeds and a bootstrap interval, with the seed
count: ``12.3 ± 1.2 [11.0, 13.5] (n=3)``; a group with missing cells says how many
(``(n=1, 1 missing)``), and a metric that is finite for fewer of the group's seeds than it
has says of how many (``(n=2 of 3)``). A mean with only its interval is ``0.615 [0.60, 0.63]``
(:func:`with_ci`), and a difference's interval reads as a verdict: ``above 0``, ``below 0`` or
``not settled`` (:func:`verdict`).
"""

from __future__ import annotations

import math

import pandas as pd

from posekit.condition import Condition

__all__ = [
    "mean_std",
    "with_ci",
    "verdict",
    "cell_text",
    "display",
    "LABELS",
    "level",
    "words",
    "setting",
    "duration",
    "steps",
    "CURVE_LABELS",
]

#: column headings of the metrics in display tables
LABELS = {
    "pose_return": "pose return",
    "env_return": "env return",
    "keypoint_mse": "keypoint MSE (m²)",
    "keypoint_mse_dtw": "time-warped keypoint MSE (m²)",
    "keypoint_mse_horizon": "horizon keypoint MSE (m²)",
    "length": "episode length (steps)",
    "distance": "distance (m)",
    "spearman": "Spearman ρ",
}


#: fixed decimals of a metric's display (others: three significant figures); distance to the
#: centimetre, since a policy that stands still has a distance of about 0
DIGITS = {"spearman": 3, "distance": 2}

#: what the learning-curve columns measure (a column without an entry is named as it is)
CURVE_LABELS = {
    "rollout/ep_trained_return_mean": "return of the reward trained on",
    "rollout/ep_pose_clean_return_mean": "clean pose return",
    "rollout/ep_env_return_mean": "env return",
    "rollout/ep_rew_mean": "episode return (SB3)",
    "rollout/ep_len_mean": "episode length (steps)",
    "train/loss": "PPO loss",
    "train/approx_kl": "approximate KL",
    "train/clip_fraction": "clip fraction",
    "train/entropy_loss": "entropy loss",
    "train/value_loss": "value loss",
    "train/explained_variance": "explained variance",
}


def _decimals(value: float) -> int:
    """Decimals that show three significant figures of ``value``."""
    if value == 0 or not math.isfinite(value):
        return 2
    return int(min(6, max(0, 2 - math.floor(math.log10(abs(value))))))


def _finite(value: float | None) -> bool:
    return value is not None and math.isfinite(value)


def mean_std(
    mean: float,
    std: float,
    n: int,
    digits: int | None = None,
    low: float | None = None,
    high: float | None = None,
) -> str:
    """``"12.3 ± 1.2 [11.0, 13.5] (n=3)"``: three significant figures of the mean unless
    ``digits``; the interval ``[low, high]`` when both are given and finite.

    The std and interval are left out for one seed; no seeds (every cell missing) gives
    ``"— (n=0)"``.

    :param n: the number of seeds the mean is over
    :param digits: fixed decimals for mean, std and interval (default: three significant
        figures of the mean)
    """
    if n == 0 or mean is None or not math.isfinite(mean):
        return f"— (n={n})"
    interval = _finite(low) and _finite(high) and n > 1
    if digits is None and 0 < abs(mean) < 1e-3:
        text = f"{mean:.2e}" + (f" ± {std:.1e}" if n > 1 and _finite(std) else "")
        text += f" [{low:.1e}, {high:.1e}]" if interval else ""
        return f"{text} (n={n})"
    d = _decimals(mean) if digits is None else digits
    text = f"{mean:.{d}f}" + (f" ± {std:.{d}f}" if n > 1 and _finite(std) else "")
    text += f" [{low:.{d}f}, {high:.{d}f}]" if interval else ""
    return f"{text} (n={n})"


def _num(value: float, digits: int | None = None) -> str:
    if not math.isfinite(value):
        return "—"
    return f"{value:.{_decimals(value) if digits is None else digits}f}"


def with_ci(mean: float, low: float, high: float, digits: int | None = None) -> str:
    """``0.615 [0.600, 0.630]``: three significant figures of the mean unless ``digits``; the
    mean alone without a finite interval, ``—`` without a mean."""
    if not math.isfinite(mean):
        return "—"
    d = _decimals(mean) if digits is None else digits
    if not (math.isfinite(low) and math.isfinite(high)):
        return _num(mean, d)
    return f"{_num(mean, d)} [{_num(low, d)}, {_num(high, d)}]"


def verdict(low: float, high: float) -> str:
    """``above 0``, ``below 0`` or ``not settled`` (an interval containing 0, or none)."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return "not settled"
    if low > 0:
        return "above 0"
    if high < 0:
        return "below 0"
    return "not settled"


def cell_text(row: pd.Series, metric: str) -> str:
    """One aggregated row's ``metric`` as text, with its missing cells if it has any, and
    ``of`` the row's seeds where the metric is finite for fewer of them (``(n=2 of 3)``).

    :param row: a row of :func:`posekit.report.aggregate.aggregate`
    """
    digits = DIGITS.get(metric)
    seeds = int(row["n_seeds"])
    n = int(row.get(f"{metric}_n", seeds))
    text = mean_std(
        row[f"{metric}_mean"],
        row[f"{metric}_std"],
        n,
        digits,
        row.get(f"{metric}_ci_low"),
        row.get(f"{metric}_ci_high"),
    )
    if n != seeds:
        text = text[:-1] + f" of {seeds})"
    missing = int(row.get("n_missing", 0) or 0)
    return text[:-1] + f", {missing} missing)" if missing else text


def display(aggregated: pd.DataFrame, keys: list[str], metrics: tuple[str, ...]) -> pd.DataFrame:
    """The display table of an aggregated table: ``keys`` columns, then one text per metric."""
    shown = aggregated[keys].copy()
    for m in metrics:
        shown[LABELS[m]] = [cell_text(row, m) for _, row in aggregated.iterrows()]
    return shown


def duration(seconds: float) -> str:
    """``"42.1 s"``, ``"12 min 05 s"``, ``"3 h 07 min"``."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, s = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f"{minutes} min {s:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def steps(n: float | None) -> str:
    """``"200,000"``; ``"—"`` for none."""
    return "—" if n is None or pd.isna(n) else f"{int(n):,}"


def level(condition: Condition) -> tuple[float, ...]:
    """A condition's numbers, in order: ``burst-masked p=0.3 length=10`` -> ``(0.3, 10.0)``."""
    return tuple(value for _, value in condition.fields)


def words(items: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    if len(items) < 2:
        return "".join(items)
    return f"{', '.join(items[:-1])} and {items[-1]}"


def setting(conditions: list[Condition]) -> str:
    """``" at p = 0.3"`` when every corrupted condition has that one setting, else ``""``."""
    found = {
        tuple((name, repr(value)) for name, value in c.fields)
        for c in conditions
        if c.text() != "clean"
    }
    if len(found) != 1:
        return ""
    (only,) = found
    return " at " + ", ".join(f"{k} = {v}" for k, v in only) if only else ""
