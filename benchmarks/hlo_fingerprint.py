"""Fingerprints of the compiled programs: lower the engine's Euler chunk (both loop
orders) and the RKC chunk for a small batch (B = 8, N = 64, random positions) and print
a hash of the StableHLO text with source locations stripped.

A refactor that should not change what runs (moving code between modules, one helper
for several copies) is checked by running this before and after it: equal hashes mean
the same program, so the speed measured before holds after. Used for the batching
module (ee2c2f9: equal hashes against c267d26 for all three chunks).

    PYTHONPATH=OLD_CHECKOUT python benchmarks/hlo_fingerprint.py
    python benchmarks/hlo_fingerprint.py
"""
import hashlib, re, sys
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
import jamshear
from jamshear import engine as EN, accumulate as A
from jamshear.dynamics import overdamped as OD
B, N = 8, 64
rng = np.random.default_rng(0)
s = jnp.asarray(rng.uniform(size=(B, N, 2)))
system = OD.System(jnp.full(B, 9.0), jnp.asarray(rng.choice([1.0, 1.4], size=(B, N))),
                   jnp.full(B, 0.01), jnp.ones(B), jnp.ones(B))
lp = OD.ListParams(1.4, 0.3, 600)
out = {}
for integ, order in [("euler", "steps"), ("euler", "samples"), ("rkc", None)]:
    cfg = jamshear.make_config([0.01] * B, 1e-2, samples=B, cycles=1, integrator=integ)
    chunk = EN.make_chunk(1000, 0.05, lp, cfg, True, None, order)
    cs = EN.chunk_stepper(1000, 0.05, lp, cfg)
    state = cs.init(s, system)
    acc = A.init(B, N, lp.capacity, cfg.K)
    f = chunk if hasattr(chunk, "lower") else jax.jit(chunk)
    txt = f.lower(state, acc, system, 50).as_text()
    txt = re.sub(r"loc\([^)]*\)", "", txt)
    txt = re.sub(r"#loc\d*", "", txt)
    out[(integ, order)] = hashlib.sha1(txt.encode()).hexdigest()[:12], len(txt)
    print(integ, order, out[(integ, order)], flush=True)
