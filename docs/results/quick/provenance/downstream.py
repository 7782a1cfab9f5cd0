import sys, json
import pandas as pd
from posekit.config import load_profile
from posekit.plan import build_plan
from posekit import stages
from posekit.store import ArtifactStore
store = ArtifactStore(sys.argv[1])
nodes = {(n.stage, n.cell): n for n in build_plan(load_profile("quick"))}
for k in [("evaluate", "Walker2d-v5 | expert"), ("sweep", "Walker2d-v5")]:
    n = nodes[k]
    if not store.exists(n.stage, n.key):
        print(k, stages.execute(n.spec(), store))
ev = store.read_table("evaluate", nodes[("evaluate", "Walker2d-v5 | expert")].key, "episodes")
sw = store.read_table("sweep", nodes[("sweep", "Walker2d-v5")].key, "sweep")
ev.to_csv(sys.argv[1] + "/ev.csv", index=False); sw.to_csv(sys.argv[1] + "/sw.csv", index=False)
print(ev.to_string()); print(sw.head(6).to_string())
