"""Walker2d quick expert + reference with the checked-out commit's code.
usage: exp.py STORE full            (uninterrupted; keeps every checkpoint in /tmp/investigate/ckpts)
       exp.py STORE resume N        (seed the expert's checkpoint folder with ppo_N_steps.zip, then execute)
"""
import hashlib, json, shutil, sys, time, logging
from pathlib import Path
import posekit
from posekit.config import load_profile
from posekit.plan import build_plan
from posekit import stages
from posekit.store import ArtifactStore

logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
store_dir, mode = sys.argv[1], sys.argv[2]
print("posekit from", posekit.__file__, flush=True)
store = ArtifactStore(store_dir)
nodes = {(n.stage, n.cell): n for n in build_plan(load_profile("quick"))}
ex, ref = nodes[("expert", "Walker2d-v5")], nodes[("reference", "Walker2d-v5")]
print("expert key", ex.key, "reference key", ref.key, "params", json.dumps(ex.params), "options", ex.options, flush=True)
ck = store.checkpoint_dir("expert", ex.key)
t0 = time.time()
if mode == "full":
    spec = ex.spec(); stage = stages.STAGES["expert"]
    assert stage.code_version == spec.code_version
    with store.writer(spec.stage, spec.key) as out:
        summary = stage.run(spec.params | spec.options, spec.inputs, store, out)
        for p in sorted(Path(ck).iterdir()):
            shutil.copy2(p, "/tmp/investigate/ckpts/" + p.name)
        out.commit(cell=spec.cell, name=spec.name, params=spec.params, inputs=spec.inputs,
                   code_version=spec.code_version, seed=spec.params.get("seed"), summary=summary)
    shutil.rmtree(ck, ignore_errors=True)
else:
    n = int(sys.argv[3])
    Path(ck).mkdir(parents=True, exist_ok=True)
    shutil.copy2(f"/tmp/investigate/ckpts/ppo_{n}_steps.zip", Path(ck) / f"ppo_{n}_steps.zip")
    summary = stages.execute(ex.spec(), store)
t1 = time.time()
print("expert summary", summary, "wall %.1f s" % (t1 - t0), flush=True)
rsum = stages.execute(ref.spec(), store)
t2 = time.time()
h = lambda p: hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16]
m = store.manifest("reference", ref.key)
print("RESULT", json.dumps({"mode": sys.argv[2:], "length": rsum["length"], "env_return": rsum["env_return"],
      "terminated": rsum["terminated"], "expert_wall_s": round(t1 - t0, 1), "ref_wall_s": round(t2 - t1, 1),
      "resumed_from": summary.get("resumed_from"),
      "frames_sha": {k: v.get("sha256", "")[:16] for k, v in m.files.items()}}), flush=True)
