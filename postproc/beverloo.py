"""Beverloo's correlation (thesis eq. 1): fits of C and k, and the un-choking take-off.

Beverloo correlation (thesis eq. 1): fit of C and k across orifice sizes and tube
diameters, and detection of the un-choking take-off.

Eq. 1:  W = C rho_b sqrt(g) (D_o - k d_p)^(5/2)

W mass flow rate (kg/s), D_o orifice diameter, d_p particle diameter, rho_b = phi rho_p the
bulk density (eq. 26 without the gas term), g = |gravity|. C and k are fitted jointly by
weighted nonlinear least squares (weights 1/sigma_i², sigma_i = ci95_i / t_{0.975, dof_i} from
each run's batch-means interval and its dof, ``mass_flow_rate_dof``; CI_DOF = 9 where a run
did not record it); the 95 % intervals come from the covariance scaled by the reduced
chi-square, with Student-t on n - 2 degrees of freedom. C and k are strongly correlated
(a larger k with a larger C fits nearly as well): ``C_k_correlation`` = cov(C, k) /
sqrt(var C var k) is reported with the free fit, and beside it the one-parameter fit with k
held at ``k_fixed`` (default 1.5, the thesis' value): W_i = C B_i, B_i = rho_b sqrt(g)
(D_o,i - k d)^(5/2), weighted least squares, half-width t_{0.975, n-1} sqrt(chi2_red / sum w B²).

Un-choking (the thesis' section 3.1 and 5.4: "a transition from dense flows to dilute flows
inside the tube", where the points leave the Beverloo curve): when the orifice approaches the
tube diameter the orifice no longer chokes the flow and the tube goes dilute. The tube's
packing fraction decides it where it was measured: a run is un-choked when its tube packing
fraction lies more than ``dilute_drop`` below the dense value of its tube (the median of the
tube's ``min_points`` smallest orifices, choked by construction). A flow rate more than
``n_sigma`` combined sigmas off the curve of the smaller orifices while the tube stays dense
is *not* un-choking (the curve's shape over D_o/d departs from eq. 1, or the small-orifice
fit extrapolates badly): the point is kept and listed under ``departures``. Only where a run
has no packing fraction does the residual alone exclude it. A forward pass grows each tube's
curve from its smallest orifices upward; a backward pass then looks at the largest remaining
orifice of each tube against all the other points; everything above an excluded orifice of
the same tube is excluded too.
"""
from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence

import numpy as np

from tubeflow.core.flowrate import CI_DOF
from tubeflow.core.params import GRAVITY
from tubeflow.core.stats import clean_sigma, fit_curve, paule_mandel_scatter, sigma_from_ci95, t975


def beverloo_mass_flow_rate(orifice_diameter, C: float, k: float, bulk_density, particle_diameter,
                            g: float = GRAVITY):
    """Eq. 1: W = C rho_b sqrt(g) (D_o - k d_p)^(5/2) (kg/s); zero where D_o <= k d_p."""
    base = np.clip(np.asarray(orifice_diameter, dtype=float) - k * np.asarray(particle_diameter, dtype=float), 0, None)
    return C * np.asarray(bulk_density, dtype=float) * math.sqrt(g) * base ** 2.5


def _as_arrays(n, *values):
    return [np.array(np.broadcast_to(np.asarray(v, dtype=float), (n,))) for v in values]


def flow_rate_sigma(mass_flow_rate_ci95, mass_flow_rate_dof=None, n: Optional[int] = None) -> np.ndarray:
    """Standard errors of the runs' flow rates from their 95 % half-widths and the dof each was
    made with (per point; NaN or None -> :data:`tubeflow.core.flowrate.CI_DOF`)."""
    ci = np.asarray(mass_flow_rate_ci95, dtype=float)
    n = ci.size if n is None else n
    ci = np.array(np.broadcast_to(ci, (n,)), dtype=float)
    if mass_flow_rate_dof is None:
        return np.asarray(sigma_from_ci95(ci, CI_DOF), dtype=float)
    dof = np.array(np.broadcast_to(np.asarray(mass_flow_rate_dof, dtype=float), (n,)), dtype=float)
    dof = np.where(np.isfinite(dof) & (dof >= 1), dof, CI_DOF)
    return np.array([c / t975(k) if np.isfinite(c) else np.nan for c, k in zip(ci, dof)])


def _scatter_choice(extra_scatter) -> Optional[float]:
    """None for 'auto' (estimated), else the fixed relative scatter (>= 0)."""
    if isinstance(extra_scatter, str) and extra_scatter == "auto":
        return None
    try:
        tau = float(extra_scatter)
    except (TypeError, ValueError):
        tau = float("nan")
    if not (math.isfinite(tau) and tau >= 0):
        raise ValueError(f"extra_scatter = {extra_scatter!r}: allowed 'auto' or a number >= 0 (relative to W)")
    return tau


def _with_scatter(solve, W, sigma, extra_scatter):
    """(fit at the stated sigmas, fit with the extra relative scatter, tau): sigma_i² + (tau W_i)²,
    tau fixed or, for 'auto', :func:`tubeflow.core.stats.paule_mandel_scatter` (chi2_red = 1)."""
    def total(tau):
        return sigma if (tau == 0 or sigma is None) else np.sqrt(sigma ** 2 + (tau * W) ** 2)
    fit0 = solve(sigma)
    choice = _scatter_choice(extra_scatter)
    if sigma is None:
        return fit0, fit0, 0.0
    tau = paule_mandel_scatter(lambda t: solve(total(t))["chi2_reduced"], rel_tol=1e-3) if choice is None else choice
    return fit0, (fit0 if tau == 0 else solve(total(tau))), float(tau)


def fit_beverloo(orifice_diameter, mass_flow_rate, mass_flow_rate_ci95, particle_diameter,
                 bulk_density, g: float = GRAVITY, C0: float = 0.6, k0: float = 1.5,
                 mass_flow_rate_dof=None, extra_scatter=0.0) -> Dict[str, object]:
    """Joint weighted fit of eq. 1's C and k.

    Arrays (or scalars broadcast over the points): orifice_diameter (m), mass_flow_rate (kg/s),
    mass_flow_rate_ci95 (kg/s, the weights), particle_diameter (m), bulk_density (kg/m³),
    mass_flow_rate_dof (the half-widths' dof; default CI_DOF). Returns C, k, C_ci95, k_ci95,
    cov (2x2), C_k_correlation, chi2_reduced (at the stated sigmas), dof, r2, n_points,
    extra_scatter_rel.

    ``extra_scatter``: a relative scatter tau of the points about eq. 1 beyond their own
    intervals, sigma_i² -> sigma_i² + (tau W_i)² (0: none, the weights are the runs' own
    intervals; 'auto': tau estimated so that chi2_red = 1, Paule-Mandel,
    :func:`tubeflow.core.stats.paule_mandel_scatter`). Where eq. 1 does not describe the points
    (chi2_red >> 1) the stated-sigma weights let the runs that happened to run longest decide
    C and k; with 'auto' each point weighs by its total uncertainty (coverage with planted
    scatter: tests/test_coverage_beverloo.py).
    Raises ValueError with fewer than 3 points (no interval with 2 parameters and 2 points).
    """
    Do = np.asarray(orifice_diameter, dtype=float)
    n = Do.size
    W, ci, d, rho = _as_arrays(n, mass_flow_rate, mass_flow_rate_ci95, particle_diameter, bulk_density)
    if n < 3:
        raise ValueError(f"Beverloo fit needs at least 3 orifice sizes, got {n}")
    _scatter_choice(extra_scatter)
    k_max = 0.999 * float(np.min(Do / d))
    sigma = clean_sigma(flow_rate_sigma(ci, mass_flow_rate_dof, n), n)

    def model(idx, C, k):
        i = idx.astype(int)
        return beverloo_mass_flow_rate(Do[i], C, k, rho[i], d[i], g)

    idx = np.arange(n, dtype=float)

    first: List[Dict[str, object]] = []

    def solve(sig):
        # the refits with an extra scatter start from the stated-sigma solution (same minimum basin)
        starts = [(first[0]["params"]["C"], first[0]["params"]["k"])] if first else \
            [(None, k_start) for k_start in (min(k0, 0.9 * k_max), 0.5 * k_max, 0.1 * k_max)]
        best = None
        for c_start, k_start in starts:
            if c_start is None:
                base = np.clip(Do - k_start * d, 1e-12, None)
                c_start = float(np.median(W / (rho * math.sqrt(g) * base ** 2.5)))
            try:
                fit = fit_curve(model, idx, W, p0=[c_start, k_start], sigma=sig,
                                bounds=([0.0, 0.0], [np.inf, k_max]), names=["C", "k"])
            except ValueError:
                continue
            cost = float(np.sum((fit["residuals"] / (sig if sig is not None else 1.0)) ** 2))
            if best is None or cost < best[0]:
                best = (cost, fit)
        if best is None:
            raise ValueError("Beverloo fit did not converge")
        if not first:
            first.append(best[1])
        return best[1]

    fit0, fit, tau = _with_scatter(solve, W, sigma, extra_scatter)
    cov = np.asarray(fit["cov"], dtype=float)
    corr = float(cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1])) if (np.all(np.isfinite(cov)) and
                                                                    cov[0, 0] > 0 and cov[1, 1] > 0) else float("nan")
    return dict(C=fit["params"]["C"], k=fit["params"]["k"], C_ci95=fit["ci95"]["C"], k_ci95=fit["ci95"]["k"],
                cov=fit["cov"].tolist(), C_k_correlation=corr, chi2_reduced=fit0["chi2_reduced"], dof=fit["dof"],
                r2=fit["r2"], n_points=int(n), extra_scatter_rel=tau)


def fit_beverloo_k_fixed(orifice_diameter, mass_flow_rate, mass_flow_rate_ci95, particle_diameter,
                         bulk_density, k_fixed: float = 1.5, g: float = GRAVITY,
                         mass_flow_rate_dof=None, extra_scatter=0.0) -> Dict[str, object]:
    """Eq. 1 with k held at ``k_fixed``: C by weighted least squares (module docstring).

    W_i = C B_i, B_i = rho_b sqrt(g) (D_o,i - k d)^(5/2); C = sum(w B W) / sum(w B²), w = 1/sigma²;
    half-width t_{0.975, n-1} sqrt(chi2_red / sum(w B²)) (the weights' scale set by the scatter,
    as in the free fit). Points with D_o <= k d are skipped. ``extra_scatter`` as in
    :func:`fit_beverloo`. Returns C, C_ci95, k (= k_fixed), chi2_reduced (at the stated
    sigmas), dof, r2, n_points, extra_scatter_rel. Raises ValueError with fewer than 2 usable points.
    """
    Do = np.asarray(orifice_diameter, dtype=float)
    n = Do.size
    W, ci, d, rho = _as_arrays(n, mass_flow_rate, mass_flow_rate_ci95, particle_diameter, bulk_density)
    _scatter_choice(extra_scatter)
    B = beverloo_mass_flow_rate(Do, 1.0, k_fixed, rho, d, g)
    good = np.isfinite(W) & (B > 0)
    if good.sum() < 2:
        raise ValueError(f"Beverloo fit with k = {k_fixed} needs at least 2 orifices above k d, got {int(good.sum())}")
    sig = flow_rate_sigma(ci, mass_flow_rate_dof, n)[good]
    s = clean_sigma(sig, int(good.sum()))

    def solve(sg):
        return fit_curve(lambda x, C: C * x, B[good], W[good], p0=[float(np.median(W[good] / B[good]))], sigma=sg,
                         names=["C"])

    fit0, fit, tau = _with_scatter(solve, W[good], s, extra_scatter)
    return dict(C=fit["params"]["C"], C_ci95=fit["ci95"]["C"], k=float(k_fixed), chi2_reduced=fit0["chi2_reduced"],
                dof=fit["dof"], r2=fit["r2"], n_points=int(good.sum()), extra_scatter_rel=tau)


def _prediction(fit: Dict[str, object], Do, rho, d, g):
    """Value and 1-sigma (delta method) of eq. 1 at one point for a fit result."""
    C, k = fit["C"], fit["k"]
    cov = np.asarray(fit["cov"], dtype=float)
    f = float(beverloo_mass_flow_rate(Do, C, k, rho, d, g))
    base = max(Do - k * d, 1e-15)
    grad = np.array([f / C if C else 0.0, -2.5 * f / base * d])
    var = float(grad @ cov @ grad) if np.all(np.isfinite(cov)) else 0.0
    return f, math.sqrt(max(var, 0.0))


def detect_unchoking(orifice_diameter, mass_flow_rate, mass_flow_rate_ci95, particle_diameter,
                     bulk_density, g: float = GRAVITY, packing_fraction=None, group=None,
                     n_sigma: float = 4.0, dilute_drop: float = 0.05, min_points: int = 3,
                     mass_flow_rate_dof=None) -> Dict[str, object]:
    """Iteratively exclude the un-choked take-off at the large-orifice end (module docstring).

    ``group`` labels the tube (e.g. the tube diameter) of each point; ``packing_fraction``
    is each run's tube packing fraction (NaN where unknown). Returns ``included`` (bool list),
    ``excluded`` (list of dicts index/orifice_diameter/group/reason), ``unchoked_orifice_diameter``
    (smallest excluded orifice over all tubes, None if none) and ``per_group`` (group -> smallest
    excluded orifice or None), ``dense_packing_fraction``.
    """
    Do = np.asarray(orifice_diameter, dtype=float)
    n = Do.size
    W, ci, d, rho = _as_arrays(n, mass_flow_rate, mass_flow_rate_ci95, particle_diameter, bulk_density)
    phi = _as_arrays(n, np.nan if packing_fraction is None else packing_fraction)[0]
    # group labels are set-up values (tube diameters): equal to the nanometre is one tube, so the
    # last bits a record's arithmetic left on them cannot split one tube into several
    grp = np.zeros(n) if group is None else np.round(np.asarray(group, dtype=float), 9)
    dofs = None if mass_flow_rate_dof is None else np.array(np.broadcast_to(np.asarray(mass_flow_rate_dof, float), (n,)))
    sigma = clean_sigma(flow_rate_sigma(ci, dofs, n), n)
    sigma = np.full(n, np.nan) if sigma is None else sigma
    dense: Dict[float, float] = {}
    for gval in np.unique(grp):
        smallest = [int(i) for i in np.argsort(Do) if grp[i] == gval][:min_points]
        vals = phi[smallest][np.isfinite(phi[smallest])]
        dense[float(gval)] = float(np.median(vals)) if vals.size else float("nan")
    included = np.ones(n, dtype=bool)
    excluded: List[Dict[str, object]] = []
    departures: List[Dict[str, object]] = []

    def reasons_for(i: int, reference: np.ndarray, against: str) -> List[str]:
        """Why point i is un-choked against the points ``reference`` (empty: it is not)."""
        ref_phi = dense[float(grp[i])]
        if math.isfinite(ref_phi) and math.isfinite(phi[i]):
            if phi[i] < ref_phi - dilute_drop:
                return [f"tube packing fraction {phi[i]:.3f} < dense {ref_phi:.3f} - {dilute_drop}"]
            z = off_curve(i, reference)
            if z is not None and abs(z) > n_sigma and all(dp["index"] != i for dp in departures):
                departures.append(dict(index=i, orifice_diameter=float(Do[i]), group=float(grp[i]), z=z,
                                       packing_fraction=float(phi[i]), against=against))
            return []
        z = off_curve(i, reference)
        return [f"{z:+.1f} sigma off the Beverloo fit of the {against}"] if z is not None and abs(z) > n_sigma else []

    def off_curve(i: int, reference: np.ndarray) -> Optional[float]:
        """Combined-sigma residual of point i from the eq. 1 fit of ``reference`` (None: no fit)."""
        if reference.sum() >= min_points:
            try:
                f = fit_beverloo(Do[reference], W[reference], ci[reference], d[reference], rho[reference], g,
                                 mass_flow_rate_dof=None if dofs is None else dofs[reference])
            except ValueError:
                f = None
            if f is not None:
                pred, sp = _prediction(f, Do[i], rho[i], d[i], g)
                scale = math.sqrt(max(1.0, f["chi2_reduced"])) if math.isfinite(f["chi2_reduced"]) else 1.0
                s_i = sigma[i] * scale if math.isfinite(sigma[i]) else 0.05 * pred
                return float((W[i] - pred) / math.sqrt(s_i ** 2 + sp ** 2))
        return None

    def exclude_from(i: int, reason: str) -> None:
        above = np.where(included & (grp == grp[i]) & (Do >= Do[i]))[0]
        for j in above:
            included[j] = False
            excluded.append(dict(index=int(j), orifice_diameter=float(Do[j]), group=float(grp[j]),
                                 reason=reason if j == i else f"above the un-choked orifice {Do[i]:.4g} m"))

    # forward pass: grow each tube's curve from its smallest orifices upward; the first point off
    # the curve of the smaller ones (and everything above it) is excluded. Two un-choked points
    # cannot mask each other here, as they can when each is judged against the other.
    for gval in np.unique(grp):
        order = [int(i) for i in np.argsort(Do) if grp[i] == gval]
        if len(order) <= min_points:
            continue
        reference = np.zeros(n, dtype=bool)
        reference[order[:min_points]] = True
        for i in order[min_points:]:
            why = reasons_for(i, reference | (included & (grp != gval)), "smaller orifices")
            if why:
                exclude_from(i, "; ".join(why))
                break
            reference[i] = True
    # backward pass: the largest remaining orifice of each tube against all the other points
    while included.sum() > min_points:
        flagged = []
        for gval in np.unique(grp[included]):
            members = np.where(included & (grp == gval))[0]
            i = int(members[np.argmax(Do[members])])
            others = included.copy()
            others[i] = False
            why = reasons_for(i, others, "other points")
            if why:
                flagged.append((i, "; ".join(why)))
        if not flagged:
            break
        for i, reason in flagged:
            exclude_from(i, reason)
    per_group = {}
    for gval in np.unique(grp):
        ex = [e["orifice_diameter"] for e in excluded if e["group"] == gval]
        per_group[float(gval)] = min(ex) if ex else None
    all_ex = [e["orifice_diameter"] for e in excluded]
    return dict(included=included.tolist(), excluded=excluded,
                unchoked_orifice_diameter=min(all_ex) if all_ex else None, per_group=per_group,
                dense_packing_fraction={k: (v if math.isfinite(v) else None) for k, v in dense.items()},
                departures=[dp for dp in departures if included[dp["index"]]])


def beverloo_analysis(points: Sequence[Dict[str, float]], g: float = GRAVITY,
                      fallback_packing_fraction: float = 0.6, n_sigma: float = 4.0,
                      dilute_drop: float = 0.05, k_fixed: float = 1.5, extra_scatter="auto") -> Dict[str, object]:
    """Fit eq. 1 to per-run points (dicts with orifice_diameter, mass_flow_rate,
    mass_flow_rate_ci95, particle_diameter, tube_diameter, density, packing_fraction, and
    optionally mass_flow_rate_dof: the half-width's dof, else CI_DOF).

    rho_b = phi rho_p with phi the mean measured tube packing fraction of the choked runs
    (``fallback_packing_fraction`` if no run has packing data; stated in the result).
    Returns the report's ``beverloo`` block: C, k, C_ci95, k_ci95, C_k_correlation (free fit),
    C_k_fixed, C_k_fixed_ci95, k_fixed (the fit with k held), unchoked_orifice_diameter,
    bulk_density, packing_fraction, packing_fraction_source, g, points (with ``included``),
    extra_scatter_rel (tau of the free fit; the k-fixed fit's in ``k_fixed_fit``).

    The two fits of the choked runs weigh each point by sigma_i² + (tau W_i)² with tau estimated
    (``extra_scatter`` 'auto', :func:`fit_beverloo`): the points' scatter about eq. 1 beyond their
    own intervals; ``chi2_reduced`` is the free fit's at the stated sigmas (how far eq. 1 is
    from describing them). ``extra_scatter`` = 0 weighs by the runs' own intervals alone.
    The un-choking detection is unchanged by it (its residual test uses the stated sigmas).
    """
    if len(points) < 3:
        raise ValueError(f"Beverloo fit needs at least 3 runs with a flow rate, got {len(points)}")
    P = {k: np.array([float(p.get(k, np.nan)) for p in points]) for k in
         ("orifice_diameter", "mass_flow_rate", "mass_flow_rate_ci95", "particle_diameter",
          "tube_diameter", "density", "packing_fraction", "mass_flow_rate_dof")}
    P["mass_flow_rate_dof"] = np.array([np.nan if p.get("mass_flow_rate_dof") is None else float(p["mass_flow_rate_dof"])
                                        for p in points])
    dof = P["mass_flow_rate_dof"]
    phi = P["packing_fraction"]
    have_phi = np.isfinite(phi)
    if have_phi.any():
        dense = float(np.nanmedian(phi))
        dense_runs = have_phi & (phi >= dense - dilute_drop)
        phi_used, source = float(phi[dense_runs].mean()), "measured (mean tube packing fraction of the dense runs)"
    else:
        phi_used, source = fallback_packing_fraction, f"fallback {fallback_packing_fraction} (no packing data)"
    rho_b = phi_used * P["density"]
    unch = detect_unchoking(P["orifice_diameter"], P["mass_flow_rate"], P["mass_flow_rate_ci95"],
                            P["particle_diameter"], rho_b, g, packing_fraction=phi, group=P["tube_diameter"],
                            n_sigma=n_sigma, dilute_drop=dilute_drop, mass_flow_rate_dof=dof)
    inc = np.array(unch["included"])
    if have_phi[inc].any():  # re-evaluate phi on the choked runs only
        phi_used = float(phi[inc & have_phi].mean())
        rho_b = phi_used * P["density"]
    fit = fit_beverloo(P["orifice_diameter"][inc], P["mass_flow_rate"][inc], P["mass_flow_rate_ci95"][inc],
                       P["particle_diameter"][inc], rho_b[inc], g, mass_flow_rate_dof=dof[inc], extra_scatter=extra_scatter)
    try:
        fk = fit_beverloo_k_fixed(P["orifice_diameter"][inc], P["mass_flow_rate"][inc], P["mass_flow_rate_ci95"][inc],
                                  P["particle_diameter"][inc], rho_b[inc], k_fixed, g, mass_flow_rate_dof=dof[inc],
                                  extra_scatter=extra_scatter)
    except ValueError as exc:
        fk = dict(C=None, C_ci95=None, chi2_reduced=None, dof=None, r2=None, n_points=0, reason=str(exc),
                  extra_scatter_rel=None)
    pts = []
    for i, p in enumerate(points):
        q = dict(p)
        q["included"] = bool(inc[i])
        q["bulk_density"] = float(rho_b[i])
        q["beverloo_prediction"] = float(beverloo_mass_flow_rate(P["orifice_diameter"][i], fit["C"], fit["k"],
                                                                 rho_b[i], P["particle_diameter"][i], g))
        q["beverloo_prediction_k_fixed"] = (float(beverloo_mass_flow_rate(P["orifice_diameter"][i], fk["C"], k_fixed,
                                                                          rho_b[i], P["particle_diameter"][i], g))
                                            if fk["C"] is not None else None)
        pts.append(q)
    return dict(C=fit["C"], k=fit["k"], C_ci95=fit["C_ci95"], k_ci95=fit["k_ci95"],
                C_k_correlation=fit["C_k_correlation"], C_k_fixed=fk["C"], C_k_fixed_ci95=fk["C_ci95"],
                k_fixed=float(k_fixed), k_fixed_fit=dict(chi2_reduced=fk["chi2_reduced"], dof=fk["dof"], r2=fk["r2"],
                                                         n_points=fk["n_points"], reason=fk.get("reason"),
                                                         extra_scatter_rel=fk["extra_scatter_rel"]),
                extra_scatter_rel=fit["extra_scatter_rel"],
                unchoked_orifice_diameter=unch["unchoked_orifice_diameter"],
                unchoked_per_tube_diameter={str(k): v for k, v in unch["per_group"].items()},
                excluded=unch["excluded"], departures=unch["departures"],
                dense_packing_fraction_per_tube_diameter={str(k): v for k, v in unch["dense_packing_fraction"].items()},
                chi2_reduced=fit["chi2_reduced"], dof=fit["dof"], r2=fit["r2"],
                cov=fit["cov"], n_points=fit["n_points"], bulk_density=float(np.mean(rho_b[inc])),
                packing_fraction=phi_used, packing_fraction_source=source, g=g,
                weights="1/(sigma^2 + (tau W)^2), sigma = mass_flow_rate_ci95 / t_{0.975, mass_flow_rate_dof} "
                        f"(each run's batch-means dof; {CI_DOF} where not recorded), tau = extra_scatter_rel "
                        f"({'Paule-Mandel: chi2_red = 1' if extra_scatter == 'auto' else 'fixed'})", points=pts)
