"""Fig. 5(a) at the paper's ω from the committed medium runs: mean |a^(n)|, |b^(n)| (the
particle mean of jamshear.analysis.fourier.magnitudes) at φ = 0.87, N = 1000, γ0 = 0.01 and
0.02 (absorbing samples where any), ω = 1e-3, 1e-4, 1e-5. Run from the repository root:
``python results/fig5a_omega.py > results/fig5a_omega.txt``."""
import h5py, numpy as np, jax
jax.config.update("jax_enable_x64", True)
from jamshear.analysis.fourier import magnitudes
print("# omega gamma0 samples (abs: absorbing ones only; all: none absorbing) a^(1..K) | b^(1..K) [d0]")
for w, nc in (("0.001", 10), ("0.0001", 10), ("1e-05", 4)):
    f = f"results/medium/runs/overdamped_N1000_w{w}_nc{nc}_S4_rkc.h5"
    with h5py.File(f) as h:
        g = h["gamma0"][()]; ab = h["absorbing"][()].astype(bool)
        a = h["fourier/a"][()]; b = h["fourier/b"][()]
    for g0 in (0.01, 0.02):
        sel = np.isclose(g, g0)
        use = sel & ab if (sel & ab).any() else sel
        an = np.asarray(magnitudes(a[use])); bn = np.asarray(magnitudes(b[use]))
        print(w, g0, int(use.sum()), "abs" if (sel & ab).any() else "all",
              "a:", " ".join(f"{x:.3g}" for x in an), "| b:", " ".join(f"{x:.3g}" for x in bn))
