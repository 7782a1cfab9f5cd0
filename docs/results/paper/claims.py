"""The reference study's seven claims, tested on the paper study's tables.

Run:  python docs/results/paper/claims.py REPORT_DIR [--out DIR]

REPORT_DIR holds the report's tables (``cells.csv``, ``sweep_raw.csv``, ``episodes.csv`` and
``table_experts.csv``, as ``posekit report`` writes them). Writes ``claims.csv`` (one row
per claim and env, with what was measured, its interval and the verdict) and ``claims.md``
(the same as a Markdown table) to ``--out`` (default: REPORT_DIR), and prints the Markdown.

The rules were written before any paper-study number existed (commit them with this file;
never change them after looking). Intervals are posekit's (``posekit.report.stats``, the
study's default ``Statistics``: 95% percentile bootstrap over seeds, 9,999 resamples, seed
0), on the difference, paired by seed where both sides share seeds (training seeds for the
cells, corruption seeds for the sweep). A difference is *settled* when its interval excludes
0. The verdict of a row:

- **supported**: every difference the claim rests on is settled in the claimed direction
  (and any stated size condition holds);
- **contradicted**: one of them is settled against the claimed direction (or, for a
  descriptive claim, the stated condition fails);
- **not settled**: neither (at 3 training seeds or 5 sweep seeds); the row says which part;
- **not testable**: the data cannot decide the claim whatever the policies do (claims 5 (a)
  and 6 (a) with a short reference, below);
- **no data**: a table lacks what the row needs (an env, a condition or a group with no
  finished cell, a sweep rule at no rate); the row names what is missing.

A claim's overall verdict is ``contradicted`` if any row of it is, ``supported`` only if
every row of it is (claim 3's two rows, the 200k ``main`` group and the 500k ``followup``,
both), ``waits for data`` if a row has no data, and ``not settled`` otherwise (so a claim with
a row that is not testable is at best not settled).

What "settled" means at these seed counts. With 3 paired seeds the 95% percentile interval
of the mean difference is exactly [min, max] of the three per-seed differences (each extreme
is the mean of 1/27 ≈ 3.7% of the resamples, more than the 2.5% cut off at each end), so a
difference is settled exactly when all three seeds agree in sign: with no effect at all, and
differences symmetric about 0, that happens 2 × (1/2)³ = 25% of the time. Each training-cell
row gives the permutation test's two-sided p beside it (its smallest value at 3 pairs is
2/8 = 0.25). The sweep's rows are over 5 corruption seeds on one expert
rollout, so their intervals are about the corruption's draws on that reference, not about
other experts. These two paragraphs and the rules marked "(added 2026-12-18)" below were
written after the Walker2d-v5 part's claims had been seen; none of them changes a verdict of
that part (every one of its rows is over 3 or 5 seeds, and its Table 1 and sweep are
complete), and each only withholds a verdict or says more, never gives one.

- **Fewer than 3 seeds** (added 2026-12-18): a difference over fewer than 3 pairs (or, unpaired,
  fewer than 3 seeds a side; a failed cell leaves 2) is not settled whatever its interval:
  with 2 values the interval is their [min, max], settled half the time with no effect.

**The rules at 10 seeds** (written 2026-12-20, before any cell of the 10-seed run existed;
they replace the 3-seed rules where they differ, and apply to every row):

- **Settled** now takes two things: the 95% interval of the difference excludes 0 *and* the
  two-sided permutation p is below 0.05 (``MIN_P``). An exact sign-flip test over n pairs has
  no p below 2/2^n: 0.0625 at 5 pairs, so a 5-seed row (the other Walker2d experts', below)
  can never be settled on its own; 0.002 at 10. The sweep has 10 corruption seeds for the
  same reason. Rows under 3 seeds stay not settled.
- **Both keypoint metrics.** Every row that rests on keypoint MSE (claims 3, 4 and 6 (b)) is
  made twice, on ``keypoint_mse`` (the reference study's, over each episode's own steps) and
  on ``keypoint_mse_horizon`` (over the reference's whole horizon, the last pose held after a
  fall: docs/method.md); the two rows' verdicts are compared, and a claim whose verdict
  differs between them says so (``metrics disagree`` in the overall table). The claim's
  overall verdict is the horizon metric's (a fall cannot flatter it); the table shows both.
  Claims resting on episode length (5 and 6 (a)) read the length itself, which a fall
  shortens rather than flatters: reported once.
- **The expert as a factor** (claims 3, 4 and 7, Walker2d-v5, 200k steps): one row per
  expert (training seed 0: the ``main`` group, all its seeds; seeds 1 and 2: the ``expert1``
  and ``expert2`` groups, seeds 0-4) and a **pooled** row. The pooled difference is the mean
  over experts of each expert's mean per-seed difference (experts weigh equally). Its
  interval is a two-level percentile bootstrap (9,999 resamples, ``default_rng(0)``):
  resample the experts with replacement, then each drawn expert's per-seed differences with
  replacement; chosen over a mixed model because with 3 experts a variance component is
  barely estimable and the bootstrap makes no normality assumption, while it still lets the
  interval widen with the spread between experts. Its p is an exact stratified sign-flip
  test (flips of the per-seed differences within each expert, the same statistic), a test of
  "no effect for any expert". The pooled row is settled by the same two-part rule. Each pooled
  row also gives the share of the per-seed differences' variance that lies between experts
  (one-way random-effects ANOVA, the between component clipped at 0). The claim's Walker2d
  verdict across experts is the pooled row's; the expert-0 rows (the reference study's
  setting, one expert) are shown beside it, and where a per-expert row is settled against the
  pooled direction the detail says the finding depends on the expert.
- **The reward-scale control** (claim 4): beside masked − zero, the same differences for
  ``dropout-rescaled p=0.3`` − zero and masked − rescaled, in the ``followup`` group (500k)
  and in ``main`` (200k). They do not change claim 4's verdict; they answer whether masking
  still beats zero-imputation when its reward has the clean reward's scale (rescaled − zero
  settled in claim 4's direction: yes; settled against it: no; else not settled).
- A verdict that changes from the 3-seed study gets a sentence in the results README, read
  from the trajectories (figures, clips) before any theory.

The claims and how each is measured:

1. *Zero-imputation collapses the Spearman alignment between clean and corrupted reward as p
   grows, on all three envs* (dropout sweep). Per env: ρ_zero(p=0.7) − ρ_zero(p=0.1), paired
   by sweep seed, settled below 0, and "collapse" meaning the mean ρ_zero at p = 0.7 is below
   half its mean at p = 0.1 (both over the seeds the difference pairs). Contradicted if the
   difference is settled above 0, or if it is settled below 0 but ρ_zero(0.7) keeps half or
   more of ρ_zero(0.1) (a fall, no collapse). Not settled when the mean ρ_zero(0.1) is not
   above 0 (nothing to collapse; added 2026-12-18). "As p grows" is tested at the sweep's two
   ends, p = 0.1 and 0.7.
2. *Masked scoring and hold-last keep much higher alignment than zero-imputation, with
   hold-last highest* (sweep). Per env, at every p of the sweep: masked − zero and hold −
   zero settled above 0, and hold − masked settled above 0. Contradicted if any of them is
   settled below 0 at some p (one of 15 comparisons per env, none adjusted for the others).
   "Much" higher is not tested (no size condition); the row shows the differences. A rate
   at which a rule has no rows is counted in the row's detail.
3. *Walker2d: zero-imputed dropout (p = 0.3) gives higher clean-evaluation keypoint MSE than
   clean training* (group ``main``, 200k steps; the 500k ``followup`` group as a second row).
   keypoint MSE(dropout-zero p=0.3) − keypoint MSE(clean), settled above 0.
4. *Walker2d: masked dropout (p = 0.3) improves clean-evaluation env return and lowers
   keypoint MSE relative to zero-imputation* (``followup``, 500k steps). env return(masked) −
   env return(zero) settled above 0 and keypoint MSE(masked) − keypoint MSE(zero) settled
   below 0.
5. *Hopper: several corrupted rewards still reach stable 1000-step behaviour despite low
   alignment, and clean training is highly variable across seeds* (``main``). A seed is
   *stable* when all its evaluation episodes last 1000 steps; a corrupted condition counts
   when at least one of its seeds is stable and its mean on-policy Spearman is below 0.5
   (low alignment). Part (a) holds when at least two conditions count. Part (b): the clean
   seeds' mean evaluation lengths differ by a factor of at least 2 (longest / shortest).
   Descriptive (no interval decides it; the value and interval shown are the clean seeds'
   mean length): supported when both parts hold, contradicted otherwise (part (a) failing
   contradicts even when part (b) has a single clean seed). Part (a) is *not testable* when
   the Hopper reference holds fewer than 1000 frames, or Table 1 does not say (added
   2026-12-18): an episode ends with the reference, so no seed can be stable; the row is then
   not testable, unless part (b) fails, which contradicts the claim on its own.
6. *Humanoid: even well-aligned rewards give short-horizon policies; masked dropout does not
   improve keypoint MSE over clean* (``main``). (a) Every condition with mean on-policy
   Spearman >= 0.8 has a mean evaluation length below 200 steps (a fifth of the 1000-step
   limit); descriptive (the value and interval shown are the longest such condition's mean
   length). Part (a) is *not testable* when the Humanoid reference holds 200
   frames or fewer, or Table 1 does not say (``table_experts.csv``; the second case added
   2026-12-18): an episode then ends when the reference does
   (``reward.terminate_on_reference_end``, true in every profile), so every policy is
   short-horizon by construction; the row shows the verdict the rule would give beside it.
   This is a change of the rules after looking, made on 2026-12-18 after seeing the first
   (lost) run's Humanoid-v5 expert evaluate at 100 to 176 frames and before this run had any
   Humanoid-v5 cell number; it only withholds a verdict, never gives one.
   (b) keypoint MSE(masked) − keypoint MSE(clean): settled above 0
   supports, settled below 0 contradicts, an interval containing 0 is not settled (an
   absence of improvement is not shown by an interval that contains 0).
7. *On each policy's own states, dropout-zero has the lowest alignment of the dropout
   conditions on every env* (``main``, the align stage's Spearman). Per env, for every other
   dropout condition X: ρ(X) − ρ(dropout-zero p=0.3) settled above 0.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from posekit.report.config import Statistics
from posekit.report.stats import difference, interval

ENVS = ("Walker2d-v5", "Hopper-v5", "Humanoid-v5")
#: claim 6's short horizon, in steps (a fifth of the 1000-step limit)
SHORT = 200
#: the episode limit; claim 5's stable seed lasts this long
LIMIT = 1000
#: the fewest pairs (or seeds a side, unpaired) a settled difference needs
MIN_N = 3
#: a settled difference's permutation p is below this
MIN_P = 0.05
STATS = Statistics()
ZERO, MASKED = "dropout-zero p=0.3", "dropout-masked p=0.3"
RESCALED = "dropout-rescaled p=0.3"
HORIZON = "keypoint_mse_horizon"
#: the keypoint metrics a row on keypoint MSE is made on: the reference study's, the horizon's
MSE_METRICS = ("keypoint_mse", HORIZON)
METRIC_NAMES = {"keypoint_mse": "keypoint MSE", HORIZON: "horizon keypoint MSE"}
#: the Walker2d-v5 experts by training seed, and the 200k group that trains on each
EXPERTS = ((0, "main"), (1, "expert1"), (2, "expert2"))
#: resamples of the pooled rows' two-level bootstrap
RESAMPLES = 9_999
COLUMNS = ["claim", "env", "measure", "value", "ci_low", "ci_high", "n", "verdict", "detail"]


def _seeds(frame: pd.DataFrame, column: str) -> dict[int, float]:
    return dict(zip(frame["seed"].astype(int), frame[column].astype(float), strict=True))


def _direction(low: float, high: float) -> int:
    """+1 settled above 0, -1 settled below 0, 0 not settled (or no interval)."""
    if math.isnan(low) or math.isnan(high):
        return 0
    return 1 if low > 0 else -1 if high < 0 else 0


def _settled(d) -> int:
    """:func:`_direction` of a difference whose permutation p is below :data:`MIN_P`; 0 when
    it is not, or when it is over fewer than :data:`MIN_N` seeds."""
    if d.n < MIN_N or not d.test.p_value < MIN_P:
        return 0
    return _direction(d.low, d.high)


def _evidence(d) -> str:
    """The pairing, n and the permutation test's p of a difference, for a row's detail."""
    if d.n < 2 or math.isnan(d.mean):
        return f"n = {d.n}: no interval"
    text = f"{d.pairing}, n = {d.n}, permutation p = {d.test.p_value:.3g}"
    if d.n < MIN_N:
        text += f"; under {MIN_N} seeds: not settled"
    elif not d.test.p_value < MIN_P and _direction(d.low, d.high):
        text += f"; p not below {MIN_P}: not settled"
    return text


class _Pooled:
    """A difference pooled over experts, shaped like a difference for :func:`_row`."""

    def __init__(self, per_expert: dict[int, np.ndarray]) -> None:
        groups = [d for d in per_expert.values() if len(d)]
        self.n = sum(len(d) for d in groups)
        self.experts = len(groups)
        self.pairing = f"pooled over {self.experts} experts"
        nan = math.nan
        if self.experts < 2 or any(len(d) < 2 for d in groups):
            self.mean = float(np.mean([d.mean() for d in groups])) if groups else nan
            self.low = self.high = self.between = nan
            self.test = _P(nan)
            return
        self.mean = float(np.mean([d.mean() for d in groups]))
        rng = np.random.default_rng(STATS.seed)
        means = np.empty(RESAMPLES)
        for r in range(RESAMPLES):
            drawn = rng.integers(0, len(groups), len(groups))
            means[r] = np.mean([rng.choice(groups[i], len(groups[i])).mean() for i in drawn])
        self.low, self.high = (float(v) for v in np.percentile(means, [2.5, 97.5]))
        self.test = _P(_stratified_sign_flip(groups))
        self.between = _between_share(groups)


class _P:
    def __init__(self, p_value: float) -> None:
        self.p_value = p_value


def _stratified_sign_flip(groups: list[np.ndarray]) -> float:
    """Exact two-sided p of the mean of per-expert means under sign flips within experts."""
    values = np.concatenate(groups)
    owner = np.concatenate([np.full(len(d), i) for i, d in enumerate(groups)])
    weights = np.array([1 / (len(groups) * len(groups[i])) for i in owner])
    n = len(values)
    if n > 20:
        raise ValueError(f"{n} pairs: the exact test enumerates 2^n sign flips")
    signs = 1 - 2 * ((np.arange(2**n)[:, None] >> np.arange(n)) & 1)
    null = signs @ (weights * values)
    observed = float(weights @ values)
    return float(np.mean(np.abs(null) >= abs(observed) - 1e-12))


def _between_share(groups: list[np.ndarray]) -> float:
    """The between-expert share of the per-seed differences' variance (one-way random
    effects, method of moments, the between component clipped at 0)."""
    k, sizes = len(groups), np.array([len(d) for d in groups])
    total = sizes.sum()
    grand = np.concatenate(groups).mean()
    msb = sum(len(d) * (d.mean() - grand) ** 2 for d in groups) / (k - 1)
    msw = sum(((d - d.mean()) ** 2).sum() for d in groups) / (total - k)
    n0 = (total - (sizes**2).sum() / total) / (k - 1)
    between = max(0.0, (msb - msw) / n0)
    return float(between / (between + msw)) if between + msw > 0 else math.nan


def _pooled_evidence(d: _Pooled) -> str:
    if math.isnan(d.low):
        return f"{d.pairing}, n = {d.n}: no interval"
    return (
        f"{d.pairing}, n = {d.n}, stratified sign-flip p = {d.test.p_value:.3g}, "
        f"between-expert share of variance {d.between:.0%}"
    )


def _missing(claim: int, env: str, what: str, measure: str = "") -> dict:
    """A row that says what the tables lack."""
    nan = math.nan
    return {
        "claim": claim,
        "env": env,
        "measure": measure,
        "value": nan,
        "ci_low": nan,
        "ci_high": nan,
        "n": 0,
        "verdict": "no data",
        "detail": what,
    }


def _verdict(directions: Iterable[int], wanted: Iterable[int]) -> str:
    pairs = list(zip(directions, wanted, strict=True))
    if any(d == -w for d, w in pairs):
        return "contradicted"
    if all(d == w for d, w in pairs):
        return "supported"
    return "not settled"


def _row(claim: int, env: str, measure: str, d, verdict: str, detail: str = "") -> dict:
    return {
        "claim": claim,
        "env": env,
        "measure": measure,
        "value": d.mean,
        "ci_low": d.low,
        "ci_high": d.high,
        "n": d.n,
        "verdict": verdict,
        "detail": detail,
    }


def _cells(cells: pd.DataFrame, env: str, group: str, condition: str) -> pd.DataFrame:
    ok = cells["status"] == "ok"
    return cells[ok & (cells.env == env) & (cells.group == group) & (cells.condition == condition)]


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _sweep(sweep: pd.DataFrame, env: str, rule: str, p: float) -> dict[int, float]:
    rows = sweep[(sweep.env == env) & (sweep.rule == rule) & (sweep.p.round(6) == round(p, 6))]
    return _seeds(rows, "spearman")


def claim1(sweep: pd.DataFrame) -> list[dict]:
    rows = []
    for env in ENVS:
        low, high = _sweep(sweep, env, "zero", 0.1), _sweep(sweep, env, "zero", 0.7)
        if not low or not high:
            rows.append(_missing(1, env, "no zero-imputation sweep rows at p = 0.1 and 0.7"))
            continue
        d = difference(high, low, STATS)
        direction = _settled(d)
        seeds = [s for s in sorted(set(low) & set(high)) if _finite(low[s], high[s])]
        base = sum(low[s] for s in seeds) / len(seeds) if seeds else math.nan
        kept = sum(high[s] for s in seeds) / len(seeds) / base if base > 0 else math.nan
        if math.isnan(kept):
            verdict = "not settled"
            detail = f"mean ρ_zero(0.1) is {base:.3g}, not above 0: nothing to collapse"
        elif direction > 0 or (direction < 0 and kept >= 0.5):
            verdict = "contradicted"
        elif direction < 0:
            verdict = "supported"
        else:
            verdict = "not settled"
        if not math.isnan(kept):
            detail = f"ρ_zero(0.7) keeps {kept:.0%} of ρ_zero(0.1)"
        rows.append(_row(1, env, "ρ_zero(p=0.7) − ρ_zero(p=0.1)", d, verdict, detail))
    return rows


def claim2(sweep: pd.DataFrame) -> list[dict]:
    rows = []
    for env in ENVS:
        rates = sorted(sweep[(sweep.env == env) & (sweep.p > 0)].p.unique())
        directions: list[int] = []
        counts: dict[str, list[int]] = {}
        smallest = None
        lacking = []
        for p in rates:
            zero, masked, hold = (_sweep(sweep, env, r, p) for r in ("zero", "masked", "hold"))
            if not (zero and masked and hold):
                lacking.append(f"{p:g}")
                continue
            for name, a, b in (
                ("masked > zero", masked, zero),
                ("hold > zero", hold, zero),
                ("hold > masked", hold, masked),
            ):
                d = difference(a, b, STATS)
                direction = _settled(d)
                directions.append(direction)
                counts.setdefault(name, []).append(direction)
                if name == "hold > masked" and (smallest is None or d.mean < smallest.mean):
                    smallest = d
        if not directions or smallest is None:
            rows.append(_missing(2, env, "no rate with sweep rows of all three rules"))
            continue
        verdict = _verdict(directions, [1] * len(directions))
        detail = "; ".join(
            f"{name} settled at {sum(d == 1 for d in ds)} of {len(ds)} rates"
            + (f", the reverse at {sum(d == -1 for d in ds)}" if -1 in ds else "")
            for name, ds in counts.items()
        )
        if lacking:
            detail += f"; a rule has no rows at p = {', '.join(lacking)} (left out)"
        rows.append(_row(2, env, "smallest hold − masked ρ over p", smallest, verdict, detail))
    return rows


def _paired(a: pd.DataFrame, b: pd.DataFrame, metric: str) -> np.ndarray:
    """Per-seed differences a − b of ``metric`` over the seeds both have."""
    x, y = _seeds(a, metric), _seeds(b, metric)
    shared = sorted(s for s in set(x) & set(y) if _finite(x[s], y[s]))
    return np.array([x[s] - y[s] for s in shared])


def _experts(
    claim: int,
    cells: pd.DataFrame,
    a: str,
    b: str,
    metric: str,
    wanted: int,
    measure: str,
) -> list[dict]:
    """The per-expert rows (training seeds 1 and 2) and the pooled row of a − b on Walker2d-v5
    at 200k steps (the expert-0 row is the caller's ``main`` row)."""
    env, rows, per = "Walker2d-v5", [], {}
    higher = metric not in MSE_METRICS and metric != "keypoint_mse_dtw"
    for seed, group in EXPERTS:
        left, right = _cells(cells, env, group, a), _cells(cells, env, group, b)
        if left.empty or right.empty:
            where, what = f"{env} (expert {seed})", f"no finished {a} or {b} cell"
            rows.append(_missing(claim, where, what, measure))
            continue
        per[seed] = _paired(left, right, metric)
        if seed == 0:
            continue
        d = difference(_seeds(left, metric), _seeds(right, metric), STATS, higher)
        verdict = _verdict([_settled(d)], [wanted])
        rows.append(_row(claim, f"{env} (expert {seed}, 200k)", measure, d, verdict, _evidence(d)))
    if len(per) < len(EXPERTS):
        where = f"{env} (experts pooled, 200k)"
        rows.append(_missing(claim, where, "an expert has no cells", measure))
        return rows
    pooled = _Pooled(per)
    direction = _direction(pooled.low, pooled.high) if pooled.test.p_value < MIN_P else 0
    verdict = _verdict([direction], [wanted])
    detail = _pooled_evidence(pooled)
    against = [
        r["env"]
        for r in rows
        if r["verdict"] in ("supported", "contradicted")
        and (r["verdict"] == "supported") != (verdict == "supported")
    ]
    if against:
        detail += f"; depends on the expert: {', '.join(against)} settled otherwise"
    rows.append(_row(claim, f"{env} (experts pooled, 200k)", measure, pooled, verdict, detail))
    return rows


def claim3(cells: pd.DataFrame) -> list[dict]:
    rows = []
    for metric in MSE_METRICS:
        name = METRIC_NAMES[metric]
        for group in ("main", "followup"):
            zero = _cells(cells, "Walker2d-v5", group, ZERO)
            clean = _cells(cells, "Walker2d-v5", group, "clean")
            where = f"Walker2d-v5 ({group})"
            if zero.empty or clean.empty:
                what = f"no finished {ZERO} or clean cell"
                rows.append(_missing(3, where, what, f"{name} zero − clean"))
                continue
            d = difference(_seeds(zero, metric), _seeds(clean, metric), STATS, False)
            verdict = _verdict([_settled(d)], [1])
            rows.append(_row(3, where, f"{name} zero − clean", d, verdict, _evidence(d)))
        rows += _experts(3, cells, ZERO, "clean", metric, 1, f"{name} zero − clean")
    return rows


def claim4(cells: pd.DataFrame) -> list[dict]:
    env, rows = "Walker2d-v5", []
    masked = _cells(cells, env, "followup", MASKED)
    zero = _cells(cells, env, "followup", ZERO)
    if masked.empty or zero.empty:
        for metric in MSE_METRICS:
            measure = f"env return masked − zero (with {METRIC_NAMES[metric]})"
            what = f"no finished {MASKED} or {ZERO} cell"
            rows.append(_missing(4, f"{env} (followup)", what, measure))
    else:
        ret = difference(_seeds(masked, "env_return"), _seeds(zero, "env_return"), STATS)
        for metric in MSE_METRICS:
            mse = difference(_seeds(masked, metric), _seeds(zero, metric), STATS, False)
            verdict = _verdict([_settled(ret), _settled(mse)], [1, -1])
            detail = (
                f"env return: {_evidence(ret)}; {METRIC_NAMES[metric]} masked − zero "
                f"{mse.mean:+.4f} [{mse.low:+.4f}, {mse.high:+.4f}] ({_evidence(mse)})"
            )
            measure = f"env return masked − zero (with {METRIC_NAMES[metric]})"
            rows.append(_row(4, f"{env} (followup)", measure, ret, verdict, detail))
    # the reward-scale control, beside it (it does not enter the verdict)
    for group in ("followup", "main"):
        for a, b, wanted in ((RESCALED, ZERO, 1), (MASKED, RESCALED, 0)):
            left, right = _cells(cells, env, group, a), _cells(cells, env, group, b)
            where = f"{env} ({group}, control)"
            short = {RESCALED: "rescaled", ZERO: "zero", MASKED: "masked"}
            if left.empty or right.empty:
                what, measure = (
                    f"no finished {a} or {b} cell",
                    f"env return {short[a]} − {short[b]}",
                )
                rows.append(_missing(4, where, what, measure))
                continue
            ret = difference(_seeds(left, "env_return"), _seeds(right, "env_return"), STATS)
            mse = difference(_seeds(left, HORIZON), _seeds(right, HORIZON), STATS, False)
            directions = [_settled(ret), _settled(mse)]
            if wanted:
                verdict = "control: " + _verdict(directions, [1, -1])
            else:
                verdict = "control: " + ", ".join(
                    f"{m} {'higher' if x > 0 else 'lower' if x < 0 else 'not settled'}"
                    for m, x in zip(("env return", "horizon MSE"), directions, strict=True)
                )
            detail = (
                f"env return: {_evidence(ret)}; horizon keypoint MSE {mse.mean:+.4f} "
                f"[{mse.low:+.4f}, {mse.high:+.4f}] ({_evidence(mse)})"
            )
            measure = f"env return {short[a]} − {short[b]}"
            rows.append(_row(4, where, measure, ret, verdict, detail))
    # masked − zero per expert and pooled at 200k, on env return and on each keypoint metric
    rows += _experts(4, cells, MASKED, ZERO, "env_return", 1, "env return masked − zero")
    for metric in MSE_METRICS:
        name = METRIC_NAMES[metric]
        rows += _experts(4, cells, MASKED, ZERO, metric, -1, f"{name} masked − zero")
    return rows


def _stable(episodes: pd.DataFrame, env: str, group: str, condition: str) -> dict[int, bool]:
    rows = episodes[
        (episodes.env == env) & (episodes.group == group) & (episodes.condition == condition)
    ]
    return {int(s): bool((r["length"] >= 1000).all()) for s, r in rows.groupby("seed")}


def claim5(
    cells: pd.DataFrame, episodes: pd.DataFrame, reference_length: float = math.nan
) -> list[dict]:
    env = "Hopper-v5"
    main = cells[(cells.env == env) & (cells.group == "main") & (cells.status == "ok")]
    if main.empty:
        return [_missing(5, env, "no finished main-group cell")]
    counted = []
    for condition, part in main.groupby("condition"):
        if condition == "clean":
            continue
        stable = _stable(episodes, env, "main", str(condition))
        rho = float(part["spearman"].mean())
        if any(stable.values()) and rho < 0.5:
            counted.append(f"{condition} (ρ {rho:.2f}, {sum(stable.values())} stable seeds)")
    clean = main[main.condition == "clean"]
    lengths = clean["length"].astype(float).dropna()
    ratio = float(lengths.max() / lengths.min()) if len(lengths) > 1 else math.nan
    part_a, part_b = len(counted) >= 2, ratio >= 2
    if not part_a:
        verdict = "contradicted"
    elif math.isnan(ratio):
        verdict = "not settled"
    else:
        verdict = "supported" if part_b else "contradicted"
    ci = interval(lengths.to_numpy(), STATS)
    d = _Descriptive(float(lengths.mean()), ci.low, ci.high, len(lengths))
    detail = (
        f"(a) {len(counted)} corrupted conditions with a stable seed and ρ < 0.5"
        + (f": {'; '.join(counted)}" if counted else "")
        + f"; (b) clean seeds' mean evaluation lengths {', '.join(f'{x:.0f}' for x in lengths)}"
        f" (longest / shortest {ratio:.2f})"
    )
    if not reference_length >= LIMIT:  # NaN too: Table 1 does not say
        held = "not in Table 1" if math.isnan(reference_length) else f"{reference_length:.0f}"
        detail += (
            f"; the reference holds {held} frames, not {LIMIT}, so no seed can be shown stable:"
            f" (a) not testable (the rule alone would say {verdict})"
        )
        # part (b) failing still contradicts the claim; otherwise it waits on (a)
        verdict = "contradicted" if not math.isnan(ratio) and not part_b else "not testable"
    return [_row(5, env, "clean mean evaluation length", d, verdict, detail)]


class _Descriptive:
    """A mean with its interval, shaped like a difference for :func:`_row`."""

    def __init__(self, mean: float, low: float, high: float, n: int) -> None:
        self.mean, self.low, self.high, self.n = mean, low, high, n


def claim6(cells: pd.DataFrame, reference_length: float = math.nan) -> list[dict]:
    env = "Humanoid-v5"
    main = cells[(cells.env == env) & (cells.group == "main") & (cells.status == "ok")]
    if main.empty:
        what = "no finished main-group cell"
        return [_missing(6, f"{env} (a)", what, "longest mean evaluation length, ρ >= 0.8")] + [
            _missing(6, f"{env} (b)", what, f"{METRIC_NAMES[metric]} masked − clean")
            for metric in MSE_METRICS
        ]
    rows = []
    by = main.groupby("condition").agg(spearman=("spearman", "mean"), length=("length", "mean"))
    aligned = by[by.spearman >= 0.8]
    short = bool((aligned.length < SHORT).all()) if len(aligned) else False
    longest = aligned.length.idxmax() if len(aligned) else None
    values = main[main.condition == longest]["length"].astype(float) if longest else []
    ci = interval(pd.Series(values).to_numpy(dtype=float), STATS)
    d = _Descriptive(
        float(aligned.length.max()) if len(aligned) else math.nan, ci.low, ci.high, len(values)
    )
    detail = (
        f"(a) {len(aligned)} conditions with mean ρ >= 0.8, mean evaluation lengths "
        + ", ".join(f"{c} {r.length:.0f}" for c, r in aligned.iterrows())
    )
    verdict = ("supported" if short else "contradicted") if len(aligned) else "not settled"
    if not reference_length > SHORT:  # NaN too: Table 1 does not say
        held = "not in Table 1" if math.isnan(reference_length) else f"{reference_length:.0f}"
        detail += (
            f"; the reference holds {held} frames, so every episode "
            f"{'may end' if math.isnan(reference_length) else 'ends'} by then:"
            f" not testable (the rule alone would say {verdict})"
        )
        verdict = "not testable"
    rows.append(
        _row(6, f"{env} (a)", "longest mean evaluation length, ρ >= 0.8", d, verdict, detail)
    )
    masked, clean = main[main.condition == MASKED], main[main.condition == "clean"]
    for metric in MSE_METRICS:
        measure = f"{METRIC_NAMES[metric]} masked − clean"
        if masked.empty or clean.empty:
            rows.append(_missing(6, f"{env} (b)", f"no finished {MASKED} or clean cell", measure))
            continue
        m = difference(_seeds(masked, metric), _seeds(clean, metric), STATS, False)
        rows.append(_row(6, f"{env} (b)", measure, m, _verdict([_settled(m)], [1]), _evidence(m)))
    return rows


def claim7(cells: pd.DataFrame) -> list[dict]:
    rows = []
    for env in ENVS:
        main = cells[(cells.env == env) & (cells.group == "main") & (cells.status == "ok")]
        zero = main[main.condition == ZERO]
        others = sorted(
            c for c in main.condition.unique() if c.startswith("dropout-") and c != ZERO
        )
        if zero.empty or not others:
            rows.append(_missing(7, env, f"no finished {ZERO} cell, or no other dropout cell"))
            continue
        diffs = {
            c: difference(
                _seeds(main[main.condition == c], "spearman"), _seeds(zero, "spearman"), STATS
            )
            for c in others
        }
        directions = [_settled(d) for d in diffs.values()]
        closest = min(diffs.values(), key=lambda d: d.mean)
        detail = "; ".join(
            f"{c} − zero {d.mean:+.3f} [{d.low:+.3f}, {d.high:+.3f}] ({_evidence(d)})"
            for c, d in diffs.items()
        )
        rows.append(
            _row(
                7,
                env,
                "smallest ρ(X) − ρ(dropout-zero)",
                closest,
                _verdict(directions, [1] * len(directions)),
                detail,
            )
        )
    align = cells[cells.status == "ok"]
    rows += _experts(7, align, MASKED, ZERO, "spearman", 1, "ρ(masked) − ρ(dropout-zero)")
    return rows


def _deciding(rows: pd.DataFrame, claim: int, metric: str) -> pd.DataFrame:
    """The rows a claim's overall verdict reads on ``metric`` (``keypoint_mse`` or the
    horizon's): not the controls, not the 5-seed other experts' own rows, and of the rows on a
    keypoint metric only those on ``metric``."""
    mine = rows[rows.claim == claim]
    keep = ~mine.verdict.str.startswith("control") & ~mine.env.str.contains(r"\(expert [12]")
    on = mine.measure.str.contains("horizon keypoint MSE")
    other = mine.measure.str.contains("keypoint MSE") & ~on
    wanted = other if metric == "keypoint_mse" else on
    return mine[keep & (wanted | ~(on | other))]


def _combine(verdicts: list[str], expected: int) -> str:
    if "contradicted" in verdicts:
        return "contradicted"
    if len(verdicts) < expected or "no data" in verdicts:
        return "waits for data"
    return "supported" if all(v == "supported" for v in verdicts) else "not settled"


def overall(rows: pd.DataFrame, claim: int, envs: int) -> str:
    """A claim's verdict from its rows (the module's docstring), on the horizon keypoint
    metric, with ``metrics disagree`` where the reference study's metric gives another;
    ``envs`` deciding rows are expected."""
    horizon = _combine(list(_deciding(rows, claim, HORIZON).verdict), envs)
    plain = _combine(list(_deciding(rows, claim, "keypoint_mse").verdict), envs)
    if plain != horizon:
        return f"{horizon} (metrics disagree: on keypoint MSE {plain})"
    return horizon


def _reference_length(folder: Path, env: str) -> float:
    """The env's reference length from Table 1 (NaN without it)."""
    path = folder / "table_experts.csv"
    if not path.exists():  # a report written before tables were named after what they show
        path = folder / "table1_experts.csv"
    if not path.exists():
        return math.nan
    experts = pd.read_csv(path)
    rows = experts[experts.env == env]
    return float(rows.reference_length.iloc[0]) if len(rows) else math.nan


def claims(folder: Path) -> pd.DataFrame:
    cells = pd.read_csv(folder / "cells.csv")
    if HORIZON not in cells.columns:  # a report made before the horizon metric existed
        cells[HORIZON] = math.nan
    sweep = pd.read_csv(folder / "sweep_raw.csv")
    if "simulator" in sweep.columns:  # camera-rate rows are not the reference study's sweep
        sweep = sweep[sweep["simulator"].astype(bool)]
    episodes = pd.read_csv(folder / "episodes.csv")
    rows = (
        claim1(sweep)
        + claim2(sweep)
        + claim3(cells)
        + claim4(cells)
        + claim5(cells, episodes, _reference_length(folder, "Hopper-v5"))
        + claim6(cells, _reference_length(folder, "Humanoid-v5"))
        + claim7(cells)
    )
    return pd.DataFrame(rows, columns=COLUMNS)


#: how many deciding rows (:func:`_deciding`) each claim has in the full study
ROWS = {1: 3, 2: 3, 3: 3, 4: 3, 5: 1, 6: 2, 7: 4}


def markdown(table: pd.DataFrame) -> str:
    lines = [
        "| claim | env | measured | value [95% CI] | n | verdict | detail |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in table.itertuples():
        ci = "" if math.isnan(r.ci_low) else f" [{r.ci_low:.4g}, {r.ci_high:.4g}]"
        value = "" if math.isnan(r.value) else f"{r.value:.4g}{ci}"
        lines.append(
            f"| {r.claim} | {r.env} | {r.measure} | {value} | {r.n} | {r.verdict} | {r.detail} |"
        )
    lines += ["", "| claim | overall verdict |", "|---|---|"]
    lines += [f"| {c} | {overall(table, c, n)} |" for c, n in ROWS.items()]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=Path, help="folder with cells.csv, sweep_raw.csv, episodes.csv")
    ap.add_argument("--out", type=Path, default=None, help="where to write (default: REPORT)")
    args = ap.parse_args()
    out = args.out or args.report
    table = claims(args.report)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "claims.csv", index=False)
    text = markdown(table)
    (out / "claims.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
