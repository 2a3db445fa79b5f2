#!/usr/bin/env python3
"""A straightforward numpy reference of cb-kdr's objective and optimiser, for `cb bench kdr`.

Same objective (eq. 6, centred Gaussian Gram matrices, exact solves), same defaults
(standardised data, median-heuristic widths with factor 0.5*sqrt(d/M), eps 1e-3), same
optimiser (Stiefel steepest descent, Armijo backtracking, QR retraction, 3 annealing stages
from 3x the width, 60 iterations each, gKDR-free random starts: 3 of them).
Usage: kdr_numpy.py X.csv Y.csv d  -> prints {"fit_s": ..., "objective": ...}
"""
import json
import sys
import time

import numpy as np


def sqd(z):
    g = z @ z.T
    d = np.diag(g)
    return np.maximum(d[:, None] + d[None, :] - 2 * g, 0.0)


def center(k):
    return k - k.mean(0, keepdims=True) - k.mean(1, keepdims=True) + k.mean()


def median_dist(z):
    d = np.sqrt(sqd(z)[np.triu_indices(len(z), 1)])
    return float(np.median(d))


def objective(x, kyc, b, s, eps, grad=False):
    n = len(x)
    k = np.exp(-sqd(x @ b) / (2 * s * s))
    a = center(k) + n * eps * np.eye(n)
    rk = np.linalg.solve(a, kyc)
    j = np.trace(rk)
    if not grad:
        return j
    g = np.linalg.solve(a, rk.T)
    w = center(g) * k
    lap = np.diag(w.sum(1)) - w
    return j, (2 / (s * s)) * x.T @ (lap @ (x @ b))


def qf(a):
    q, r = np.linalg.qr(a)
    return q * np.sign(np.diag(r))


def descend(x, kyc, b, s, eps, iters=60, tol=1e-6):
    j, g = objective(x, kyc, b, s, eps, True)
    step, small, prev = 0.5, 0, None
    for _ in range(iters):
        btg = b.T @ g
        xi = g - b @ ((btg + btg.T) / 2)
        gn = np.linalg.norm(xi)
        if gn < 1e-10:
            break
        t = step * 2
        if prev is not None:
            sv, yv = b - prev[0], xi - prev[1]
            sy = float(np.sum(sv * yv))
            if sy > 0:
                t = min(float(np.sum(sv * sv)) / sy * gn, 1.0)
        ok, gc = False, None
        for trial in range(20):
            c = qf(b - xi * (t / gn))
            if trial == 0:
                jc, gc = objective(x, kyc, c, s, eps, True)
            else:
                jc, gc = objective(x, kyc, c, s, eps), None
            if jc <= j - 1e-4 * t / gn * gn * gn:
                ok = True
                break
            t *= 0.5
        if not ok:
            break
        step = t
        rel = (j - jc) / abs(j)
        prev = (b, xi)
        b = c
        if gc is None:
            j, g = objective(x, kyc, b, s, eps, True)
        else:
            j, g = jc, gc
        small = small + 1 if rel < tol else 0
        if small >= 2:
            break
    return b, j


def main():
    x = np.loadtxt(sys.argv[1], delimiter=",", ndmin=2)
    y = np.loadtxt(sys.argv[2], delimiter=",", ndmin=2)
    d = int(sys.argv[3])
    t0 = time.perf_counter()
    x = (x - x.mean(0)) / x.std(0, ddof=1)
    y = (y - y.mean(0)) / y.std(0, ddof=1)
    n, m = x.shape
    sx = 0.5 * median_dist(x) * np.sqrt(d / m)
    sy = median_dist(y)
    kyc = center(np.exp(-sqd(y) / (2 * sy * sy)))
    rng = np.random.default_rng(0)
    best = None
    for _ in range(3):
        b = qf(rng.standard_normal((m, d)))
        b, j = descend(x, kyc, b, sx * 3.0, 1e-3, iters=20)
        if best is None or j < best[1]:
            best = (b, j)
    b = best[0]
    b, j = descend(x, kyc, b, sx * 3.0 ** 0.5, 1e-3, iters=20)
    b, j = descend(x, kyc, b, sx, 1e-3, iters=60)
    print(json.dumps({"fit_s": time.perf_counter() - t0, "objective": float(j)}))


if __name__ == "__main__":
    main()
