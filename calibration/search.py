"""Root finding on noisy, expensive functions: the search logic of both calibrations. Pure Python.

Both searches are *deterministic functions of the evaluations*: the next point depends only
on the results so far. A driver that caches every evaluation (the calibration drivers keep
one run folder per point; tests use :class:`JsonMemo`) therefore resumes an interrupted
search by simply running it again: the finished points are read back, the search takes the
same steps, and only the missing evaluations cost anything. A finished search costs nothing
to rerun.

:func:`local_root_search` — angle of repose vs friction (several seeds per point):
    1. evaluate the initial points with ``seeds_per_level`` seeds each;
    2. seed-average per point, enforce monotonicity (pool-adjacent-violators), check that the
       target is bracketed (else evaluate the bound on the target's side, once);
    3. locate the root by linear interpolation of the monotone means, then fit a straight line
       y = a + b t(x) (t = ln x or x) to every evaluation within ``window`` of it in t
       (at least two points and three evaluations); the root of the line is the estimate, its
       95 % interval comes from the line's covariance (delta method, Student-t with n - 2
       dof; the scatter of the evaluations about the line is the noise);
    4. stop when the interval half-width <= ``x_tol`` or ``max_evaluations`` is reached, else
       evaluate the estimate (rounded to ``decimals``) with new seeds and go to 2.

:func:`regression_secant` — wall friction vs flow-rate misfit (one noisy value per point):
    the first step uses a prior slope (Newton step), later steps the root of a weighted
    straight line through every point so far (weights 1 / sigma^2: a secant step that
    averages noise instead of amplifying it); steps are limited to ``max_step`` and the
    bounds; stop when |misfit| <= ``tol``, when the misfit is within its own 95 % interval
    of zero, on a repeated point, at a bound that does not bracket, or after
    ``max_iterations``.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np


def t975(dof: int) -> float:
    try:
        from scipy.stats import t as student_t
        return float(student_t.ppf(0.975, max(1, dof)))
    except ImportError:  # pragma: no cover
        return {1: 12.71, 2: 4.30, 3: 3.18, 4: 2.78, 5: 2.57, 6: 2.45, 7: 2.36, 8: 2.31}.get(dof, 2.2)


@dataclass
class Evaluation:
    x: float
    seed: int
    y: float                    # NaN if the evaluation failed
    ok: bool
    info: Dict = field(default_factory=dict)


# ------------------------------------------------------------------------------ caching
class JsonMemo:
    """A cache of evaluations in one JSON file (written atomically after every new entry)."""

    def __init__(self, path: str):
        self.path = path
        self.data: Dict[str, Dict] = {}
        if os.path.exists(path):
            with open(path) as fh:
                self.data = json.load(fh)
        self.n_new = 0

    @staticmethod
    def key(*parts) -> str:
        return "|".join(repr(p) for p in parts)

    def get(self, key: str) -> Optional[Dict]:
        return self.data.get(key)

    def put(self, key: str, value: Dict) -> None:
        self.data[key] = value
        self.n_new += 1
        tmp = self.path + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(self.data, fh, indent=1, sort_keys=True)
        os.replace(tmp, self.path)


def deterministic_noise(x: float, seed: int, scale: float) -> float:
    """Reproducible pseudo-random noise for a (point, seed) pair (tests, stand-in functions)."""
    h = hashlib.sha256(f"{x:.10g}|{seed}".encode()).digest()
    u1 = (int.from_bytes(h[:8], "big") + 0.5) / 2 ** 64
    u2 = (int.from_bytes(h[8:16], "big") + 0.5) / 2 ** 64
    return scale * math.sqrt(-2 * math.log(u1)) * math.cos(2 * math.pi * u2)


# ------------------------------------------------------------------------------ helpers
def isotonic(values: Sequence[float], weights: Sequence[float], increasing: bool = True) -> np.ndarray:
    """Pool-adjacent-violators: the closest monotone sequence (weighted least squares)."""
    v = np.asarray(values, dtype=float) * (1 if increasing else -1)
    w = np.asarray(weights, dtype=float)
    blocks = [[v[i], w[i], 1] for i in range(len(v))]
    out: List[List[float]] = []
    for b in blocks:
        out.append(b)
        while len(out) > 1 and out[-2][0] > out[-1][0]:
            m2, w2, n2 = out.pop()
            m1, w1, n1 = out.pop()
            out.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2, n1 + n2])
    res = np.concatenate([np.full(int(n), m) for m, _, n in out])
    return res * (1 if increasing else -1)


def weighted_line(t: np.ndarray, y: np.ndarray, w: Optional[np.ndarray] = None):
    """y = a + b t by (weighted) least squares; returns a, b, cov (2x2, residual-scaled), dof, sd."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    w = np.ones_like(t) if w is None else np.asarray(w, dtype=float)
    A = np.column_stack([np.ones_like(t), t])
    W = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(A * W[:, None], y * W, rcond=None)
    a, b = float(coef[0]), float(coef[1])
    n = t.size
    dof = n - 2
    resid = y - (a + b * t)
    if dof > 0:
        s2 = float(np.sum(w * resid ** 2) / dof)
        try:
            cov = s2 * np.linalg.inv(A.T @ (A * w[:, None]))
        except np.linalg.LinAlgError:
            cov = np.full((2, 2), np.nan)
    else:
        s2, cov = float("nan"), np.full((2, 2), np.nan)
    return a, b, cov, dof, math.sqrt(s2) if math.isfinite(s2) else float("nan")


def line_root(a: float, b: float, cov: np.ndarray, dof: int, target: float) -> Tuple[float, float]:
    """Root t* of a + b t = target and its 95 % half-width (delta method)."""
    if b == 0 or not math.isfinite(b):
        return float("nan"), float("inf")
    ts = (target - a) / b
    if not np.all(np.isfinite(cov)) or dof < 1:
        return ts, float("inf")
    g = np.array([-1.0 / b, -ts / b])
    var = float(g @ cov @ g)
    return ts, t975(dof) * math.sqrt(max(var, 0.0))


# ------------------------------------------------------------------------------ search 1
def estimate_root(evals: Sequence[Evaluation], target: float, increasing: bool = True,
                  transform: str = "log", window: float = 0.5, min_levels: int = 2) -> Dict:
    """The root estimate from the evaluations so far (step 2-3 of the module docstring)."""
    fwd = (lambda x: math.log(x)) if transform == "log" else (lambda x: x)
    inv = (lambda t: math.exp(t)) if transform == "log" else (lambda t: t)
    ok = [e for e in evals if e.ok and math.isfinite(e.y)]
    levels = sorted({e.x for e in ok})
    out = dict(root=float("nan"), ci95=float("inf"), lo=float("nan"), hi=float("nan"), bracketed=False,
               side=None, levels=levels, means=[], monotone_means=[], window_lo=float("nan"),
               window_hi=float("nan"), intercept=float("nan"), slope=float("nan"), residual_sd=float("nan"),
               n_evaluations=len(ok), n_fit=0, fit_x=[])
    if not levels:
        return out
    means = np.array([np.mean([e.y for e in ok if e.x == x]) for x in levels])
    counts = np.array([sum(1 for e in ok if e.x == x) for x in levels], dtype=float)
    mono = isotonic(means, counts, increasing)
    out.update(means=means.tolist(), monotone_means=mono.tolist())
    lo_val, hi_val = (mono[0], mono[-1]) if increasing else (mono[-1], mono[0])
    if not (lo_val <= target <= hi_val) or len(levels) < 2:
        # which end needs extending: target above the largest response -> the side giving larger y
        above = target > max(mono)
        out["side"] = "hi" if (above == increasing) else "lo"
        out["root"] = levels[-1] if out["side"] == "hi" else levels[0]
        return out
    out["bracketed"] = True
    tl = np.array([fwd(x) for x in levels])
    # linear interpolation of the monotone means (first crossing)
    s = 1 if increasing else -1
    k = int(np.nonzero(s * (mono - target) >= 0)[0][0])
    if k == 0:
        t0 = tl[0]
    else:
        y0, y1 = mono[k - 1], mono[k]
        t0 = tl[k - 1] + (target - y0) * (tl[k] - tl[k - 1]) / (y1 - y0) if y1 != y0 else 0.5 * (tl[k - 1] + tl[k])
    # local window: levels within `window` of t0, widened until >= min_levels levels, >= 3 evaluations
    order = np.argsort(np.abs(tl - t0))
    chosen = [i for i in order if abs(tl[i] - t0) <= window]
    for i in order:
        n_eval = sum(counts[j] for j in chosen)
        if len(chosen) >= min_levels and n_eval >= 3:
            break
        if i not in chosen:
            chosen.append(int(i))
    xs = {levels[i] for i in chosen}
    fit = [e for e in ok if e.x in xs]
    t = np.array([fwd(e.x) for e in fit])
    y = np.array([e.y for e in fit])
    a, b, cov, dof, sd = weighted_line(t, y)
    out.update(window_lo=min(xs), window_hi=max(xs), intercept=a, slope=b, residual_sd=sd, n_fit=len(fit),
               fit_x=sorted(xs))
    if (b > 0) != increasing or b == 0:
        out.update(root=inv(t0), ci95=float("inf"))        # no usable local slope: interpolation only
        return out
    ts, h = line_root(a, b, cov, dof, target)
    if not math.isfinite(ts):
        out.update(root=inv(t0))
        return out
    lo, hi = inv(ts - h) if math.isfinite(h) else float("nan"), inv(ts + h) if math.isfinite(h) else float("nan")
    out.update(root=inv(ts), lo=lo, hi=hi, ci95=0.5 * (hi - lo) if math.isfinite(h) else float("inf"))
    return out


def local_root_search(evaluate: Callable[[float, int], Evaluation], target: float, bounds: Tuple[float, float],
                      initial: Sequence[float], seeds_per_level: int = 2, max_evaluations: int = 12,
                      x_tol: float = 0.05, window: float = 0.5, transform: str = "log", increasing: bool = True,
                      decimals: int = 3, log: Callable[[str], None] = print) -> Dict:
    """Find x with E[f(x)] = target (module docstring). ``evaluate(x, seed)`` -> Evaluation.

    Returns dict(status, root, ci95, lo, hi, evaluations (list of dicts), rounds (estimates)).
    status: converged | budget | not_bracketed.
    """
    lo_b, hi_b = bounds
    evals: List[Evaluation] = []
    rounds: List[Dict] = []

    def run_level(x: float, n_new: int) -> int:
        x = round(min(max(x, lo_b), hi_b), decimals)
        used = {e.seed for e in evals if e.x == x}
        seed, done = 1, 0
        while done < n_new and len(evals) < max_evaluations:
            if seed not in used:
                evals.append(evaluate(x, seed))
                done += 1
            seed += 1
        return done

    for x in initial:
        run_level(x, seeds_per_level)
    status = "budget"
    tried_bounds = set()
    while True:
        est = estimate_root(evals, target, increasing, transform, window)
        est["round"] = len(rounds)
        rounds.append(est)
        if not est["bracketed"]:
            bound = hi_b if est["side"] == "hi" else lo_b
            if bound in tried_bounds or round(bound, decimals) in {e.x for e in evals if e.ok}:
                status = "not_bracketed"
                break
            tried_bounds.add(bound)
            log(f"[search] target {target} not bracketed by the points so far: evaluating the bound {bound}")
            if run_level(bound, seeds_per_level) == 0:
                break
            continue
        log(f"[search] round {est['round']}: root {est['root']:.4g} +- {est['ci95']:.3g} "
            f"({est['n_evaluations']} evaluations, local fit on {est['fit_x']})")
        if est["ci95"] <= x_tol:
            status = "converged"
            break
        if len(evals) >= max_evaluations:
            break
        if run_level(est["root"], seeds_per_level) == 0:
            break
    final = rounds[-1]
    final["status"] = status
    return dict(status=status, root=final["root"], ci95=final["ci95"], lo=final["lo"], hi=final["hi"],
                target=target, evaluations=[asdict(e) for e in evals], rounds=rounds)


# ------------------------------------------------------------------------------ search 2
@dataclass
class MisfitPoint:
    x: float
    misfit: float            # NaN if failed
    ci95: float
    ok: bool
    info: Dict = field(default_factory=dict)


def regression_estimate(points: Sequence[MisfitPoint]) -> Dict:
    """Root of the weighted straight line misfit = a + b x through the successful points, with
    a 95 % interval (needs >= 2 points; with exactly 2 the interval propagates the points' own
    intervals, otherwise the residual-scaled covariance)."""
    ok = [p for p in points if p.ok and math.isfinite(p.misfit)]
    out = dict(root=float("nan"), ci95=float("inf"), slope=float("nan"), intercept=float("nan"), n=len(ok))
    if len(ok) < 2 or len({p.x for p in ok}) < 2:
        return out
    x = np.array([p.x for p in ok])
    y = np.array([p.misfit for p in ok])
    sig = np.array([p.ci95 / 1.96 if (math.isfinite(p.ci95) and p.ci95 > 0) else np.nan for p in ok])
    if np.isfinite(sig).any():
        sig[~np.isfinite(sig)] = np.nanmedian(sig)
    else:
        sig[:] = 1.0
    w = 1.0 / sig ** 2
    a, b, cov, dof, _ = weighted_line(x, y, w)
    if dof < 1:
        # exact secant through two points: propagate their own (absolute) intervals
        A = np.column_stack([np.ones_like(x), x])
        cov = np.linalg.inv(A.T @ (A * w[:, None]))
        ts, _ = line_root(a, b, cov, 1, 0.0)
        g = np.array([-1.0 / b, -ts / b]) if b else np.array([np.nan, np.nan])
        h = 1.96 * math.sqrt(max(float(g @ cov @ g), 0.0)) if b else float("inf")
    else:
        # scale by max(1, reduced chi^2): the points' intervals are a lower bound on the noise
        chi2r = float(np.sum(w * (y - a - b * x) ** 2) / dof)
        ts, h = line_root(a, b, cov / max(chi2r, 1e-300) * max(chi2r, 1.0), dof, 0.0)
    out.update(root=ts, ci95=h, slope=b, intercept=a)
    return out


def regression_secant(evaluate: Callable[[float], MisfitPoint], x0: float, prior_slope: float,
                      bounds: Tuple[float, float], tol: float, max_iterations: int, max_step: float = 0.3,
                      decimals: int = 3, log: Callable[[str], None] = print) -> Dict:
    """Drive the misfit to zero (module docstring). ``evaluate(x)`` -> MisfitPoint.

    Returns dict(status, root, ci95, best (the point with the smallest |misfit|), history
    (list of dicts with the step taken from each point)). status: converged |
    converged_within_noise | max_iterations | stalled | not_bracketed | failed.
    """
    lo_b, hi_b = bounds
    pts: List[MisfitPoint] = []
    history: List[Dict] = []
    x = round(min(max(x0, lo_b), hi_b), decimals)
    status = "max_iterations"
    for it in range(max_iterations):
        p = evaluate(x)
        pts.append(p)
        row = dict(iteration=it, x=p.x, misfit=p.misfit, ci95=p.ci95, ok=p.ok, info=p.info, next_x=float("nan"))
        history.append(row)
        if not p.ok:
            status = "failed"
            log(f"[tune] iteration {it}: evaluation at {x} failed")
            break
        log(f"[tune] iteration {it}: x = {x}, misfit = {p.misfit:+.4f} +- {p.ci95:.4f}")
        if abs(p.misfit) <= tol:
            status = "converged"
            break
        if math.isfinite(p.ci95) and abs(p.misfit) <= p.ci95:
            status = "converged_within_noise"
            break
        if it == max_iterations - 1:
            break
        ok = [q for q in pts if q.ok]
        best = min(ok, key=lambda q: abs(q.misfit))
        reg = regression_estimate(ok)
        if math.isfinite(reg["root"]) and reg["slope"] * prior_slope > 0:
            x_new = reg["root"]
        else:                               # one point, or a line with the wrong sign: prior Newton step
            x_new = best.x - best.misfit / prior_slope
        x_new = min(max(x_new, best.x - max_step), best.x + max_step)
        x_new = round(min(max(x_new, lo_b), hi_b), decimals)
        row["next_x"] = x_new
        if any(abs(q.x - x_new) < 0.5 * 10 ** -decimals for q in pts):
            at_bound = x_new in (round(lo_b, decimals), round(hi_b, decimals))
            status = "not_bracketed" if at_bound else "stalled"
            log(f"[tune] next point {x_new} was evaluated already: {status}")
            break
        x = x_new
    ok = [q for q in pts if q.ok]
    reg = regression_estimate(ok)
    best = min(ok, key=lambda q: abs(q.misfit)) if ok else None
    return dict(status=status, root=reg["root"], ci95=reg["ci95"], slope=reg["slope"], intercept=reg["intercept"],
                best=asdict(best) if best else None, history=history)
