import sys, json, posekit
from posekit.config import load_profile
from posekit.plan import build_plan
cfg = load_profile("quick")
nodes = build_plan(cfg)
out = {"file": posekit.__file__}
for n in nodes:
    if n.cell == "Walker2d-v5" and n.stage in ("expert", "reference"):
        out[n.stage] = {"key": n.key, "code": n.code_version, "params": n.params, "options": n.options}
print(json.dumps(out))
