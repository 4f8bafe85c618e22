"""Root finding on noisy, expensive functions: the search logic of both calibrations. Pure Python.

Both searches are *deterministic functions of the evaluations*: the next point depends only
on the results so far. A driver that caches every evaluation (the calibration drivers keep
one run folder per point; tests use :class:`JsonMemo`) therefore resumes an interrupted
search by simply running it again: the finished points are read back, the search takes the
same steps, and only the missing evaluations cost anything. A finished search costs nothing
to rerun.

:func:`local_root_search` — angle of repose vs friction (several seeds per point):
    1. evaluate the initial points with ``seeds_per_level`` seeds each;
    2. seed-average per point and find the first pair of neighbouring points whose means
       enclose the target (or pool the means into a monotone sequence first,
       ``bracket="isotonic"``); if none, evaluate the bound on the target's side, once, and
       if it is still not reached stop: ``plateau`` if the target is within noise of the
       largest mean, else ``not_bracketed``;
    3. locate the root by linear interpolation between that pair, then fit a straight line
       y = a + b t(x) (t = ln x or x) to every evaluation within ``window`` of it in t
       and always the bracketing pair; at least two points and three evaluations); the root of
       the line is the estimate, its 95 % interval the inverse-regression (Fieller) interval
       from the line's covariance (Student-t with n - 2 dof; the scatter of the evaluations
       about the line is the noise): asymmetric, and unbounded when the local slope is not
       significant (``target_near_max`` flags a target within noise of the largest mean: a
       plateau at the target, where larger x are hardly distinguishable from the root);
    4. stop when the interval half-width <= ``x_tol`` or ``max_evaluations`` is reached, else
       evaluate around the estimate with new seeds and go to 2: half of the round's
       evaluations at root * exp(-spread), half at root * exp(+spread) (in t; rounded to
       ``decimals``; with ``first_crossing`` not beyond the far end, see below). The symmetric pair
       pins the root as well as points at the root would, and keeps giving the slope a lever
       arm (points piled up at the root do not). With ``first_crossing`` the local fit also
       stops at the far end: the point of highest mean at or beyond the crossing (the last
       point for a monotone response; the peak for one that levels off and falls back).

:func:`regression_secant` — wall friction vs flow-rate misfit (one noisy value per point):
    the first step uses a prior slope (Newton step), later steps the root of a weighted
    straight line through every point so far (weights 1 / sigma^2: a secant step that
    averages noise instead of amplifying it); steps are limited to ``max_step`` and the
    bounds; stop when |misfit| <= ``tol``, when the misfit is within its own 95 % interval
    of zero, when the response proves flat (``insensitive``), on a repeated point, at a
    bound that does not bracket, or after ``max_iterations``.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np


from tubeflow.core.stats import Z975, sigma_from_ci95, t975  # noqa: E402,F401  (the one statistics module)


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


# ------------------------------------------------------------------------------ small functions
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


def fieller_interval(a: float, b: float, cov: np.ndarray, dof: int, target: float) -> Tuple[float, float]:
    """95 % inverse-regression (Fieller) interval of the t where a + b t = target: every t whose
    predicted response's 95 % band contains the target. Asymmetric in general; (-inf, inf) when
    the slope is not significantly different from zero (a flat response cannot locate a root)."""
    if dof < 1 or not np.all(np.isfinite(cov)):
        return float("-inf"), float("inf")
    q2 = t975(dof) ** 2
    va, vb, cab = cov[0, 0], cov[1, 1], cov[0, 1]
    A = b * b - q2 * vb
    B = 2 * (b * (a - target) - q2 * cab)
    Cc = (a - target) ** 2 - q2 * va
    if A <= 0:
        return float("-inf"), float("inf")
    disc = B * B - 4 * A * Cc
    if disc < 0:                                # cannot happen when A > 0 and the root is inside; be safe
        return float("-inf"), float("inf")
    r = math.sqrt(disc)
    return (-B - r) / (2 * A), (-B + r) / (2 * A)


def pooled_sd(evals: Sequence[Evaluation]) -> Dict[str, float]:
    """Seed-to-seed standard deviation pooled over the points with two or more evaluations."""
    by: Dict[float, List[float]] = {}
    for e in evals:
        by.setdefault(e.x, []).append(e.y)
    ss, dof = 0.0, 0
    for ys in by.values():
        if len(ys) > 1:
            ss += float(np.sum((np.asarray(ys) - np.mean(ys)) ** 2))
            dof += len(ys) - 1
    return dict(sd=math.sqrt(ss / dof) if dof else float("nan"), dof=max(dof, 1))


# ------------------------------------------------------------------------------ search 1
def estimate_root(evals: Sequence[Evaluation], target: float, increasing: bool = True,
                  transform: str = "log", window: float = 0.7, min_levels: int = 2,
                  bracket: str = "first_crossing") -> Dict:
    """The root estimate from the evaluations so far (step 2-3 of the module docstring).

    ``bracket``: ``"first_crossing"`` takes the first pair of neighbouring points (from the low
    end, in the direction of increasing response) whose seed means enclose the target: right
    for a response that rises and then levels off (or even falls back: the angle of repose of
    spheres saturates), where noise on the plateau must not hide the rise.
    ``"isotonic"`` first pools the means into a monotone sequence (pool-adjacent-violators):
    right for a response known to be monotone everywhere.
    """
    fwd = (lambda x: math.log(x)) if transform == "log" else (lambda x: x)
    inv = (lambda t: math.exp(t)) if transform == "log" else (lambda t: t)
    ok = [e for e in evals if e.ok and math.isfinite(e.y)]
    levels = sorted({e.x for e in ok})
    out = dict(root=float("nan"), ci95=float("inf"), lo=float("nan"), hi=float("nan"), bracketed=False,
               side=None, levels=levels, means=[], monotone_means=[], window_lo=float("nan"),
               window_hi=float("nan"), intercept=float("nan"), slope=float("nan"), residual_sd=float("nan"),
               n_evaluations=len(ok), n_fit=0, fit_x=[], bracket=bracket, max_mean=float("nan"),
               x_at_max_mean=float("nan"), target_near_max=False)
    if not levels:
        return out
    means = np.array([np.mean([e.y for e in ok if e.x == x]) for x in levels])
    counts = np.array([sum(1 for e in ok if e.x == x) for x in levels], dtype=float)
    mono = isotonic(means, counts, increasing) if bracket == "isotonic" else means
    out.update(means=means.tolist(), monotone_means=isotonic(means, counts, increasing).tolist(),
               max_mean=float(means.max()), x_at_max_mean=float(levels[int(np.argmax(means))]))
    # scan from the low-response end (low x if increasing) for the first point reaching the target
    order = range(len(levels)) if increasing else range(len(levels) - 1, -1, -1)
    prev, found = None, None
    for k in order:
        if mono[k] >= target:
            found = k
            break
        prev = k
    if found is None or prev is None:
        # every point below the target: go towards higher response; the first already above: lower
        towards_hi = (found is None) == increasing
        out["side"] = "hi" if towards_hi else "lo"
        out["root"] = levels[-1] if towards_hi else levels[0]
        if found is None:
            # is the target still within noise of the largest mean (a plateau at the target)?
            # (no mean reaches the target, in either direction: compare with the largest mean)
            sd = pooled_sd(ok)
            i_max = int(np.argmax(means))
            if math.isfinite(sd["sd"]):
                gap = target - means[i_max]
                out["target_near_max"] = bool(gap <= t975(sd["dof"]) * sd["sd"] / math.sqrt(counts[i_max]))
        return out
    k0, k1 = sorted((prev, found))
    out["bracketed"] = True
    s = 1 if increasing else -1
    tl = np.array([fwd(x) for x in levels])
    y0, y1 = mono[k0], mono[k1]
    t0 = tl[k0] + (target - y0) * (tl[k1] - tl[k0]) / (y1 - y0) if y1 != y0 else 0.5 * (tl[k0] + tl[k1])
    # Local window: the bracketing pair and every point within `window` of t0 (in t), widened
    # until it holds >= min_levels points and >= 3 evaluations. With first_crossing nothing
    # beyond the "far end", the point of highest mean at or beyond the crossing (for a monotone
    # response the last point, i.e. a symmetric window; for one that peaks and falls back, the
    # peak: the fall would flatten the line).
    order = np.argsort(np.abs(tl - t0))
    if increasing:
        peak = k1 + int(np.argmax(mono[k1:]))
        far_ok = lambda i: tl[i] <= tl[peak]  # noqa: E731
    else:
        peak = int(np.argmax(mono[:k0 + 1]))
        far_ok = lambda i: tl[i] >= tl[peak]  # noqa: E731
    if bracket == "isotonic":
        far_ok = lambda i: True  # noqa: E731
    chosen = sorted({int(i) for i in order if abs(tl[i] - t0) <= window and far_ok(i)} | {k0, k1})
    out.update(bracket_lo=levels[k0], bracket_hi=levels[k1], far_end=levels[peak])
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
    ts, _ = line_root(a, b, cov, dof, target)
    if not math.isfinite(ts):
        out.update(root=inv(t0))
        return out
    tlo, thi = fieller_interval(a, b, cov, dof, target)
    # Diagnostic (does not change the interval): is the target within noise of the largest
    # seed mean? Then the response barely exceeds the target anywhere (a plateau at the target),
    # and values beyond the root are hardly distinguishable from it.
    sd = sd if math.isfinite(sd) else float(np.std([e.y for e in ok], ddof=1))
    i_max = int(np.argmax(s * means))
    if math.isfinite(sd):
        out["target_near_max"] = bool(s * (means[i_max] - target) <= t975(max(dof, 1)) * sd /
                                      math.sqrt(counts[i_max]))
    lo = inv(tlo) if math.isfinite(tlo) else float("nan")
    hi = inv(thi) if math.isfinite(thi) else float("nan")
    out.update(root=inv(ts), lo=lo, hi=hi,
               ci95=0.5 * (hi - lo) if (math.isfinite(tlo) and math.isfinite(thi)) else float("inf"))
    return out


def local_root_search(evaluate: Callable[[float, int], Evaluation], target: float, bounds: Tuple[float, float],
                      initial: Sequence[float], seeds_per_level: int = 2, max_evaluations: int = 12,
                      x_tol: float = 0.05, window: float = 0.7, transform: str = "log", increasing: bool = True,
                      decimals: int = 3, bracket: str = "first_crossing", spread: float = 0.2,
                      log: Callable[[str], None] = print) -> Dict:
    """Find x with E[f(x)] = target (module docstring). ``evaluate(x, seed)`` -> Evaluation.

    Returns dict(status, root, ci95, lo, hi, evaluations (list of dicts), rounds (estimates)).
    status: converged | budget | not_bracketed | plateau. ``plateau``: the target was never
    reached up to the bound, but it lies within noise of the largest seed mean (pooled
    seed-to-seed scatter, Student-t): the response levels off at the target and x cannot be
    identified from it. ``not_bracketed``: the target lies clearly outside the reachable range.
    """
    lo_b, hi_b = bounds
    evals: List[Evaluation] = []
    rounds: List[Dict] = []
    fwd = (lambda x: math.log(x)) if transform == "log" else (lambda x: x)
    inv = (lambda t: math.exp(t)) if transform == "log" else (lambda t: t)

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
        est = estimate_root(evals, target, increasing, transform, window, bracket=bracket)
        est["round"] = len(rounds)
        rounds.append(est)
        if not est["bracketed"]:
            bound = hi_b if est["side"] == "hi" else lo_b
            if bound in tried_bounds or round(bound, decimals) in {e.x for e in evals if e.ok}:
                # never reached; within noise of the largest mean -> a plateau at the target
                status = "plateau" if est.get("target_near_max") else "not_bracketed"
                log(f"[search] target {target} not reached up to the bound: {status}")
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
        # refine around the estimate: a symmetric pair root * exp(+-spread) (in t), the points
        # split between them; the pair pins the root and keeps a lever arm for the slope
        if spread > 0 and seeds_per_level >= 2:
            t_root = fwd(est["root"])
            x_lo, x_hi = inv(t_root - spread), inv(t_root + spread)
            if bracket != "isotonic":       # not past the far end (the response may fall back there)
                far = est["far_end"]
                x_lo, x_hi = (min(x_lo, far), min(x_hi, far)) if increasing else (max(x_lo, far), max(x_hi, far))
            n_lo = seeds_per_level // 2
            got = run_level(x_lo, n_lo) + run_level(x_hi, seeds_per_level - n_lo)
        else:
            got = run_level(est["root"], seeds_per_level)
        if got == 0:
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
    #: failed because the scene's physics guards stopped it at this x (overlap, energy, ...):
    #: the numerics are unsound there, so a point closer to the good ones may succeed
    unsound: bool = False


def regression_estimate(points: Sequence[MisfitPoint]) -> Dict:
    """Root of the weighted straight line misfit = a + b x through the successful points, with
    95 % intervals of the root and the slope (needs >= 2 points). The points' own intervals give
    the covariance; with 3 or more points it is scaled by the reduced chi^2 (and Student-t used)
    when the points scatter more than their intervals say."""
    ok = [p for p in points if p.ok and math.isfinite(p.misfit)]
    out = dict(root=float("nan"), ci95=float("inf"), slope=float("nan"), intercept=float("nan"), n=len(ok),
               slope_ci95=float("inf"))
    if len(ok) < 2 or len({p.x for p in ok}) < 2:
        return out
    x = np.array([p.x for p in ok])
    y = np.array([p.misfit for p in ok])
    sig = np.array([sigma_from_ci95(p.ci95) if (math.isfinite(p.ci95) and p.ci95 > 0) else np.nan for p in ok])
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
        h = Z975 * math.sqrt(max(float(g @ cov @ g), 0.0)) if b else float("inf")
        slope_h = Z975 * math.sqrt(max(cov[1, 1], 0.0))
    else:
        # The points' intervals are a lower bound on the noise: if the scatter about the line is
        # consistent with them (reduced chi^2 <= 1) they are the noise (normal quantile); if it
        # is larger, the covariance is scaled by chi^2 and the quantile is Student-t.
        chi2r = float(np.sum(w * (y - a - b * x) ** 2) / dof)
        A = np.column_stack([np.ones_like(x), x])
        cov = np.linalg.inv(A.T @ (A * w[:, None]))
        q = Z975
        if chi2r > 1.0:
            cov, q = cov * chi2r, t975(dof)
        ts = -a / b if b else float("nan")
        g = np.array([-1.0 / b, -ts / b]) if b else np.array([np.nan, np.nan])
        h = q * math.sqrt(max(float(g @ cov @ g), 0.0)) if b else float("inf")
        slope_h = q * math.sqrt(max(cov[1, 1], 0.0))
    out.update(root=ts, ci95=h, slope=b, intercept=a, slope_ci95=slope_h)
    return out


def regression_secant(evaluate: Callable[[float], MisfitPoint], x0: float, prior_slope: float,
                      bounds: Tuple[float, float], tol: float, max_iterations: int, max_step: float = 0.3,
                      decimals: int = 3, detect_insensitive: bool = True, max_backtracks: int = 2,
                      log: Callable[[str], None] = print) -> Dict:
    """Drive the misfit to zero (module docstring). ``evaluate(x)`` -> MisfitPoint.

    Returns dict(status, root, ci95, best (the point with the smallest |misfit|), history
    (list of dicts with the step taken from each point), unsound (the x where the numerics
    failed)). status: converged | converged_within_noise | max_iterations | stalled |
    not_bracketed | insensitive | failed.
    ``insensitive``: after two or more points the misfit has kept its sign and the fitted slope's
    95 % interval holds 0 but not ``prior_slope``: the response is significantly flatter than
    expected and not distinguishable from flat, so more steps would only follow noise.
    A step onto an ``unsound`` point (the scene's guards stopped it) is taken back: up to
    ``max_backtracks`` times the next point is halfway between the best good point and the
    unsound one, and no later step goes past an unsound point (each counts as an iteration). Any
    other failed evaluation, or an unsound one without a good point, ends the search: ``failed``
    (an unsound last iteration ends it as ``max_iterations``: the good points stand).
    """
    lo_b, hi_b = bounds
    pts: List[MisfitPoint] = []
    history: List[Dict] = []
    x = round(min(max(x0, lo_b), hi_b), decimals)
    status = "max_iterations"
    unsound: List[float] = []

    def tried(x_new: float) -> bool:
        return any(abs(q.x - x_new) < 0.5 * 10 ** -decimals for q in pts)

    for it in range(max_iterations):
        p = evaluate(x)
        pts.append(p)
        row = dict(iteration=it, x=p.x, misfit=p.misfit, ci95=p.ci95, ok=p.ok, unsound=p.unsound, info=p.info,
                   next_x=float("nan"))
        history.append(row)
        if not p.ok:
            good = [q for q in pts if q.ok]
            if p.unsound:
                unsound.append(x)
            if not (p.unsound and good and len(unsound) <= max_backtracks):
                status = "failed"
                log(f"[tune] iteration {it}: evaluation at {x} failed" + (" (numerics unsound there)" if p.unsound else ""))
                break
            if it == max_iterations - 1:
                status = "max_iterations"    # out of iterations, not of sound points: the good ones stand
                log(f"[tune] iteration {it}: the numerics are unsound at x = {x}; no iteration left")
                break
            best = min(good, key=lambda q: abs(q.misfit))
            x_new = round(0.5 * (best.x + x), decimals)
            row["next_x"] = x_new
            log(f"[tune] iteration {it}: the numerics are unsound at x = {x}; back to {x_new}, halfway to {best.x}")
            if tried(x_new):
                status = "failed"
                log(f"[tune] no untried point left between {best.x} and the unsound {x}: failed")
                break
            x = x_new
            continue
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
        same_sign = len({math.copysign(1.0, q.misfit) for q in ok}) == 1
        if detect_insensitive and same_sign and math.isfinite(reg["slope_ci95"]) and \
                abs(reg["slope"]) <= reg["slope_ci95"] and abs(reg["slope"] - prior_slope) > reg["slope_ci95"]:
            status = "insensitive"
            log(f"[tune] the misfit does not respond: slope {reg['slope']:+.3f} +- {reg['slope_ci95']:.3f} per unit x "
                f"(0 inside, the prior {prior_slope:+.3f} outside): x is not identifiable from this response")
            break
        if math.isfinite(reg["root"]) and reg["slope"] * prior_slope > 0:
            x_new = reg["root"]
        else:                               # one point, or a line with the wrong sign: prior Newton step
            x_new = best.x - best.misfit / prior_slope
        x_new = min(max(x_new, best.x - max_step), best.x + max_step)
        x_new = round(min(max(x_new, lo_b), hi_b), decimals)
        for u in unsound:                   # never step onto or past a point whose numerics failed
            if (u - best.x) * (x_new - u) >= 0 and (u - best.x) * (x_new - best.x) > 0:
                x_new = round(0.5 * (best.x + u), decimals)
        row["next_x"] = x_new
        if tried(x_new):
            at_bound = x_new in (round(lo_b, decimals), round(hi_b, decimals))
            status = "not_bracketed" if at_bound else "stalled"
            log(f"[tune] next point {x_new} was evaluated already: {status}")
            break
        x = x_new
    ok = [q for q in pts if q.ok]
    reg = regression_estimate(ok)
    best = min(ok, key=lambda q: abs(q.misfit)) if ok else None
    return dict(status=status, root=reg["root"], ci95=reg["ci95"], slope=reg["slope"], intercept=reg["intercept"],
                slope_ci95=reg.get("slope_ci95", float("inf")), best=asdict(best) if best else None,
                history=history, unsound=unsound)
