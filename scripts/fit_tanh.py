"""Fits the CPU backend's tanh, x*P(x^2)/Q(x^2) on [0, 9] (P of degree 6, Q of degree 3 in
x^2), by iteratively reweighted least squares on the relative error, then evaluates the f32
coefficients in f32 arithmetic as src/backend/cpu.rs does (Horner, no fused multiply-add).
Needs numpy.   python3 scripts/fit_tanh.py"""
import numpy as np

C = 9.0
NP, NQ = 7, 4
x = np.linspace(0, C, 200001)[1:]
t = x * x
u = t / (C * C)  # a scaled variable keeps the Vandermonde columns well conditioned
f = np.tanh(x) / x
Q = np.ones_like(t)
rel = np.ones_like(t)
for it in range(30):
    A = np.hstack([np.vander(u, NP, increasing=True),
                   -(f[:, None] * np.vander(u, NQ, increasing=True)[:, 1:])])
    w = 1.0 / (f * Q)
    if it > 5:
        w = w * (1 + 50 * (rel / rel.max()) ** 2)  # pushes towards equal ripple
    sol, *_ = np.linalg.lstsq(A * w[:, None], f * w, rcond=None)
    scale = (C * C) ** -np.arange(max(NP, NQ))
    p = sol[:NP] * scale[:NP]
    q = np.concatenate([[1.0], sol[NP:]]) * scale[:NQ]
    Q = np.polyval(q[::-1], t)
    rel = np.abs(x * np.polyval(p[::-1], t) / Q - np.tanh(x)) / np.tanh(x)
print("f64 approximation error:", rel.max())
p32, q32 = p.astype(np.float32), q.astype(np.float32)
xs = np.linspace(-C, C, 2000001).astype(np.float32)
ts = xs * xs
P = p32[-1]
for c in p32[-2::-1]:
    P = P * ts + c
Qs = q32[-1]
for c in q32[-2::-1]:
    Qs = Qs * ts + c
y = np.clip(xs * P / Qs, -1, 1)
ref = np.tanh(xs.astype(np.float64))
m = ref != 0
print("f32 relative error:", (np.abs(y - ref)[m] / np.abs(ref[m])).max())
print("P:", [float(c) for c in p32])
print("Q:", [float(c) for c in q32])
