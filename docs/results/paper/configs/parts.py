"""Write the paper profile cut to one env per file: walker2d.yaml, hopper.yaml, humanoid.yaml.

Each part has the same nodes and keys as the `paper` profile's nodes of its env (only its
report differs), so parts run in separate processes into one store, and `posekit run
--profile paper` over that store then finds every node but the report cached.

Run:  python docs/results/paper/configs/parts.py
"""

from __future__ import annotations

from pathlib import Path

import yaml

from posekit.pipeline.loading import load_profile

PARTS = {"walker2d": "Walker2d-v5", "hopper": "Hopper-v5", "humanoid": "Humanoid-v5"}


def part(env: str) -> dict:
    """The paper profile's config restricted to ``env``."""
    cfg = load_profile("paper").model_dump(mode="json")
    cfg["name"] = f"paper-{env.split('-')[0].lower()}"
    cfg["envs"] = [env]
    cfg["experts"] = {e: x for e, x in cfg["experts"].items() if e == env}
    groups = []
    for group in cfg["groups"]:
        if group["envs"] is not None and env not in group["envs"]:
            continue
        group["envs"] = [env]
        kept = [c for c in group["conditions"] if env in group["condition_envs"].get(c, [env])]
        group["conditions"] = kept
        group["condition_seeds"] = {c: s for c, s in group["condition_seeds"].items() if c in kept}
        group["condition_envs"] = {}
        groups.append(group)
    cfg["groups"] = groups
    if cfg.get("detector") is not None:
        cfg["detector"]["envs"] = [env]
    report = cfg["report"]
    report["comparisons"] = []
    if report.get("mitigation") and report["mitigation"]["env"] != env:
        report["mitigation"] = None
    return cfg


def main() -> None:
    here = Path(__file__).parent
    for name, env in PARTS.items():
        header = (
            f"# The {env} part of the paper profile (same nodes and keys as `paper`; only the\n"
            "# report differs). Written by docs/results/paper/configs/parts.py.\n"
        )
        text = yaml.safe_dump(part(env), sort_keys=False)
        (here / f"{name}.yaml").write_text(header + text)


if __name__ == "__main__":
    main()
