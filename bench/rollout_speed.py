"""Steps/s of batch.rollouts (16 push falls x 1,000 steps, best of 3) for the fallsweep tree given
as argument, to compare two versions of the rollout program on one machine, one after the other:

    git worktree add /tmp/old <commit>
    python bench/rollout_speed.py /tmp/old ; python bench/rollout_speed.py .
"""
import sys, time
sys.path.insert(0, sys.argv[1])
import fallsweep, jax, numpy as np
from mujoco import mjx
from fallsweep.config import load_config
from fallsweep.scenario import scenario_of
from fallsweep import space as space_mod
from fallsweep.physics import batch as B
print(B.__file__)
cfg = load_config({"name": "s", "plan": "sobol", "n_samples": 16, "seed": 0, "chunk_size": 16,"simulation": {"duration_s": 0.5},"space": {"push_force_N": {"range": [100.0, 400.0]}}})
sc = scenario_of(cfg); mx = mjx.put_model(sc.model.mj_model)
inp = sc.inputs(space_mod.sample(cfg.space, cfg.plan, cfg.n_samples, cfg.seed, cfg.simulation.rom_set))
r = B.rollouts(sc.static, mx, inp, 1000, sc.head, sc.torso); jax.block_until_ready(r)
ts=[]
for _ in range(3):
    t=time.perf_counter(); r = B.rollouts(sc.static, mx, inp, 1000, sc.head, sc.torso); jax.block_until_ready(r); ts.append(time.perf_counter()-t)
print("best", min(ts), "steps/s", 16*1000/min(ts))
