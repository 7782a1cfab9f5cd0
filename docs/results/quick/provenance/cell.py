import sys
from posekit.config import load_profile
from posekit.plan import build_plan
from posekit import stages
from posekit.store import ArtifactStore
store = ArtifactStore(sys.argv[1])
nodes = {(n.stage, n.cell): n for n in build_plan(load_profile("quick"))}
lab = "Walker2d-v5 | clean | seed 0 | main"
for k in [("train", lab), ("evaluate", lab)]:
    n = nodes[k]
    print(k, n.key, stages.execute(n.spec(), store), flush=True)
