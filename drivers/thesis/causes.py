"""Every disagreement of the figure map gets its cause: the factors tested, or why it is open.

A map row that disagrees with the thesis ("not reproduced") is either

* **a definition** — the package's quantity is not the thesis' (another datum, a quantity the
  thesis does not define and no Hertz contact can have): the row becomes "not comparable" and
  says why;
* **genuine** — the factors that could carry the difference were varied and none explains it;
* **open** — a factor the result depends on has not been varied yet; the row names it and the
  groups that vary it (e.g. the thesis' own set-up, ``thesis_setup_friction``).

Every cause is composed from the map's own rows (the measured effect of each factor tested,
with its interval), so no number here can go stale. :func:`assign_causes` adds ``cause`` and
``cause_kind`` to each such row and returns the short list the map opens with. A driver
module, plain Python.
"""
from __future__ import annotations

import math
import re
from typing import Callable, Dict, List, Optional, Sequence

#: the thesis' set-up groups (a batch funnel on the 10 D tube): the factor the short tube lacks
SETUP_FIGURE = "thesis_setup_friction"
#: the thesis' Beverloo C and its lower end (quoted to its last digit: tolerance half of it)
THESIS_C, THESIS_C_LOW = 0.75, 0.745
#: Young's modulus of Table 4.1 (Pa) and the particle-wall Poisson ratio, for the Hertz force
THESIS_E, NU = 75.8e9, 0.235


def _fmt(v: Optional[float], h: Optional[float] = None, pct: bool = False) -> str:
    if v is None:
        return "-"
    k = 100.0 if pct else 1.0
    s = f"{k * v:+.3g}" + (f" ± {k * h:.2g}" if h is not None and math.isfinite(h) else "")
    return s + (" %" if pct else "")


def _val(rows: Dict[str, Dict[str, object]], rid: str) -> Optional[Dict[str, object]]:
    r = rows.get(rid)
    return r if r and r.get("value") is not None else None


def _effect(rows, rid: str, label: str, pct: bool = True) -> Optional[str]:
    r = _val(rows, rid)
    return f"{label} {_fmt(r['value'], r.get('ci95'), pct)} ({rid})" if r else None


def _join(parts: Sequence[Optional[str]]) -> str:
    return "; ".join(p for p in parts if p)


#: the thesis' set-up's rows: its base group's suffix in the row ids
SETUP_SUFFIX = "_D7747_d600_F75"


def _setup_state(rows) -> str:
    """What the thesis' set-up groups measured (their rows in the map), or that they have no records yet."""
    have = [r for r in rows.values() if r.get("figure") == SETUP_FIGURE and r.get("verdict") not in ("not run", None)]
    if not have:
        return (f"not yet tested: the thesis' set-up (batch funnel on the 75 mm tube, `{SETUP_FIGURE}`; its cases are "
                "planned, not run)")
    parts = []
    for key, label in (("fpw", "mu_pw"), ("fpp", "mu_pp")):
        fall = _val(rows, f"C_ratio_{key}{SETUP_SUFFIX}")
        if fall:
            parts.append(f"fall of C over {label} {fall['value']:.3g} ± {fall['ci95']:.2g} ({fall['verdict']}, "
                         f"C_ratio_{key}{SETUP_SUFFIX})")
    for sfx in ("", "_fpw0.1", "_fpw0.9", "_fpp0.3"):
        w = _val(rows, f"W_setup_over_short_tube{sfx}")
        if w:
            parts.append(f"W(set-up) / W(short tube) {w['value']:.3g} ± {w['ci95']:.2g} (W_setup_over_short_tube{sfx})")
    return "the thesis' set-up (batch funnel on the 75 mm tube) measured: " + (_join(parts) or "see its rows")


#: the set-up's factors one at a time (their rows, ``setup_factors``), as the causes cite them
FACTOR_ROWS = (("C_ratio_fpw_D7747_d600_F15", "fall of C over mu_pw with the funnel on the 2 D tube"),
               ("fall_change_funnel", "the funnel's effect on that fall"),
               ("fall_change_tube_length", "the 75 mm tube's effect on it under the funnel"),
               ("W_funnel_over_head_fpw0.1", "the funnel's effect on W (mu_pw 0.1)"),
               ("W_funnel_over_head_fpw0.9", "the funnel's effect on W (mu_pw 0.9)"),
               ("W_tube_length_under_funnel_fpw0.1", "the tube length's effect on W under the funnel (mu_pw 0.1)"),
               ("W_tube_length_under_funnel_fpw0.9", "the tube length's effect on W under the funnel (mu_pw 0.9)"),
               ("W_funnel_over_head_L75", "the funnel's effect on W on the 75 mm tube (mu_pw 0.5)"),
               ("W_setup_E8_over_E4_fpw0.1", "the stiffness's effect on W in the set-up, 8 vs 4 MPa at mu_pw 0.1"),
               ("W_setup_E4_over_E2_fpw0.9", "the stiffness's effect on W in the set-up, 4 vs 2 MPa at mu_pw 0.9 "
                                             "(4.2 mm)"))


def _factor_state(rows) -> Optional[str]:
    """The set-up's factors measured one at a time at one orifice (each ratio with its interval and
    whether it is distinguishable from 1), or None before any was run."""
    parts = []
    for rid, label in FACTOR_ROWS:
        r = _val(rows, rid)
        if r:
            parts.append(f"{label} {r['value']:.3g} ± {r['ci95']:.2g} ({r['verdict']}, {rid})")
    return ("factor by factor (5.4 mm unless stated): " + "; ".join(parts)) if parts else None


def _fall_carrier(rows) -> Optional[str]:
    """Which of the set-up's factors carries its wall-friction fall (the factor rows that are
    distinguishable from no change of the fall), once both have been measured."""
    f, t = _val(rows, "fall_change_funnel"), _val(rows, "fall_change_tube_length")
    if not (f and t):
        return None
    carriers = [name for name, r in (("the funnel", f), ("the 10 D tube", t)) if r["verdict"] == "distinguishable"]
    return ((" and ".join(carriers) if carriers else "neither the funnel nor the 10 D tube alone")
            + f" carries the set-up's fall (fall x {t['value']:.3g} ± {t['ci95']:.2g} from the tube length, "
            f"x {f['value']:.3g} ± {f['ci95']:.2g} from the funnel); what remains between the set-up's fall and the "
            "thesis' is not explained by the factors tested")


def hertz_force(area: float, particle_diameter: float, young_modulus: float = THESIS_E, nu: float = NU) -> float:
    """The normal force (N) a sphere-wall Hertz contact (eqs. 5-6, the wall of the sphere's
    material) needs for a contact area ``area`` (m²): a = sqrt(area / pi), E* = E / (2 (1 - nu²)),
    F = 4 E* a³ / (3 R), R = d / 2."""
    a = math.sqrt(area / math.pi)
    e_star = young_modulus / (2.0 * (1.0 - nu * nu))
    return 4.0 * e_star * a ** 3 / (3.0 * 0.5 * particle_diameter)


def _contact_area(rows, r) -> Dict[str, str]:
    m = re.search(r"_d(\d+)$", r["id"])
    d = int(m.group(1)) * 1e-6 if m else 6e-4
    thesis = float(re.match(r"[0-9.eE+-]+", str(r["thesis"])).group(0))
    force = hertz_force(thesis, d)
    weight = 3934.06 * math.pi * d ** 3 / 6.0 * 9.81
    bed = re.search(r"mean force per wall contact ([0-9.eE+-]+)-([0-9.eE+-]+) N", str(r.get("note", "")))
    carried = f" (this bed's wall contacts carry {bed.group(1)}-{bed.group(2)} N)" if bed else ""
    return dict(kind="definition", text=(
        f"the thesis' {thesis:.3g} m² per contact is no Hertz contact area at Table 4.1's stiffness: at 75.8 GPa "
        f"it needs {force:.3g} N per contact, {force / weight:.2g} particle weights{carried}; the thesis does not "
        f"define its area: it may be a contact area at a softened numerical stiffness, or an overlap-based or "
        f"projected area"))


def _contact_ratio(rows, r) -> Dict[str, str]:
    return dict(kind="definition", text=(
        "a ratio of the thesis' areas per contact, which are no Hertz areas at Table 4.1's stiffness (the "
        "area_per_contact rows): Hertz at one wall stress gives the package's ratio, the thesis' quantity is undefined"))


def _janssen_free_surface(rows, r) -> Dict[str, str]:
    depth = r["id"].replace("janssen_saturation_", "janssen_inlet_depth_")
    inlet = _val(rows, depth)
    return dict(kind="definition", text=(
        "measured from the bed's free surface, while the thesis' ~0.03 m is from the tube inlet (the funnel exit): "
        "the thesis' quantity is the row " + (f"{depth} ({_fmt(inlet['value'], inlet.get('ci95'))} m, {inlet['verdict']})"
                                              if inlet else depth)))


def _beverloo_c(rows, r) -> Dict[str, str]:
    phi = _val(rows, "phi_mean")
    implied = ""
    if phi and r.get("value"):
        implied = (f"the thesis' C = 0.75 with this W would need a bulk density of phi = "
                   f"{phi['value'] * r['value'] / THESIS_C:.2f} (measured {phi['value']:.3f})")
    tested = _join([
        _effect(rows, "stiffness_mass_flow_rate", "stiffness (W at 2 vs 20 MPa)"),
        "particle size (C at k = 1.5: 600 / 475 / 300 um " + ", ".join(
            f"{_val(rows, f'beverloo_Ck15_D7747_d{d}')['value']:.3g}" for d in ("600", "475", "300")
            if _val(rows, f"beverloo_Ck15_D7747_d{d}")) + ")",
        "tube diameter (7.747 / 10.922 mm " + ", ".join(
            f"{_val(rows, f'beverloo_Ck15_{g}')['value']:.3g}" for g in ("D7747_d600", "D10922_d600")
            if _val(rows, f"beverloo_Ck15_{g}")) + ")",
        _effect(rows, "tube_length_W", "tube length (W at 75 mm vs 2 D)"),
    ])
    setup = _val(rows, "W_setup_over_short_tube")
    kind, verdict = "open", None
    if setup and r.get("ci95") is not None:
        # the thesis' set-up at the same friction (mu_pw 0.5, mu_pp 0.8) scales W, so C, by its ratio
        upper = (setup["value"] + setup["ci95"]) * (r["value"] + r["ci95"])
        genuine = upper < THESIS_C_LOW
        kind = "genuine" if genuine else "open"
        verdict = (f"the thesis' set-up at the same friction scales W by {setup['value']:.3g} ± {setup['ci95']:.2g} "
                   f"(W_setup_over_short_tube): C at most {upper:.3g} there, "
                   + (f"below the thesis' {THESIS_C:g} (its lower end {THESIS_C_LOW:g})" if genuine
                      else f"which reaches the thesis' {THESIS_C:g} (its lower end {THESIS_C_LOW:g})"))
    return dict(kind=kind, text=_join([f"tested: {tested}; none moves C by the {THESIS_C - r['value']:.2f} it lacks",
                                       verdict, implied, _setup_state(rows), _factor_state(rows)]))


def _eq1_shape(rows, r) -> Dict[str, str]:
    return dict(kind="genuine", text=_join([
        "genuine at this precision: the points scatter about eq. 1 beyond the runs' own intervals (the chi2_red of "
        "this row; the Beverloo rows' notes give the scatter as a fraction of W); the thesis judged its agreement "
        "on runs without intervals, which cannot show a scatter of this size",
        _effect(rows, "stiffness_mass_flow_rate", "not the stiffness: W at 2 vs 20 MPa")]))


def _friction(rows, r) -> Dict[str, str]:
    """The short tube's friction rows: open until the thesis' set-up has measured the same fall;
    then explained by the set-up (it gives the thesis' fall) or genuine (it does not either)."""
    key = "fpp" if "fpp" in r["id"] else "fpw"
    setup = _val(rows, f"C_ratio_{key}{SETUP_SUFFIX}")
    short = ("in the short tube (2 D under a 0.5 D head, recirculating) the wall carries little of the bed above the "
             "orifice, so the wall friction's effect on C depends on the set-up")
    length = _effect(rows, "tube_length_W", "tube length alone (W at 75 mm vs 2 D, recirculating)")
    if not r["id"].startswith("C_ratio_") and setup:     # C at one end: Beverloo's C gap as well
        return dict(_setup_c(rows, r), text=_join([short, _setup_c(rows, r)["text"]]))
    if setup and setup["verdict"] == "reproduced":
        return dict(kind="set-up", text=_join([short, length, _setup_state(rows), _factor_state(rows)]))
    if setup and setup["verdict"] == "not reproduced":
        return dict(kind="genuine", text=_join([
            "tested: the thesis' own set-up; " + _setup_state(rows), _fall_carrier(rows), _factor_state(rows), length,
            _effect(rows, "stiffness_mass_flow_rate", "stiffness (W at 2 vs 20 MPa)"),
            "not yet varied in the set-up: d = 300 um"]))
    return dict(kind="open", text=_join([short, length, _setup_state(rows), _factor_state(rows)]))


def _setup_c(rows, r) -> Dict[str, str]:
    """C at one friction in the thesis' set-up: below the thesis' as Beverloo's C is in every group."""
    b = rows.get("beverloo_Ck15_D7747_d600")
    return dict(kind="open", text=_join([
        "C at k = 1.5 lies below the thesis' in every group, whatever the friction (Beverloo's C at k = 1.5, "
        f"D = 7.747 mm: {b['value']:.3g}, beverloo_Ck15_D7747_d600)" if b and b.get("value") is not None else None,
        "the friction's effect is the fall (C_ratio rows), which Beverloo's C cancels",
        _setup_state(rows)]))


def _packing(rows, r) -> Dict[str, str]:
    p600, p300 = _val(rows, "phi_mean"), _val(rows, "phi_mean_D7747_d300")
    size = (f"particle size (D/d 12.9 -> 26: phi {p600['value']:.3f} -> {p300['value']:.3f})" if p600 and p300 else None)
    return dict(kind="open", text=_join([
        "tested: " + _join([size, _effect(rows, "stiffness_packing_fraction", "stiffness (phi at 2 vs 20 MPa)"),
                            "the definition (clipped at the free surface, and read in the developed flow below the "
                            "saturation length: phi_developed)"]),
        "none closes the gap to 0.60; the thesis' 0.60 is read off its profile figure (its annulus centroid counts)",
        _setup_state(rows)]))


#: row-id pattern -> (the cause of its disagreement, the result it belongs to)
RULES: List[tuple] = [
    (r"^area_per_contact_", _contact_area, "the area per particle-wall contact"),
    (r"^area_ratio", _contact_ratio, "the area per contact between particle sizes"),
    (r"^janssen_saturation_", _janssen_free_surface, "the Janssen saturation depth from the free surface"),
    (r"^beverloo_C(k15)?_", _beverloo_c, "Beverloo's C, below the thesis' 0.75"),
    (r"^eq1_fit_", _eq1_shape, "eq. 1's shape: the choked points scatter about it"),
    (r"^C_(fpw|fpp)[0-9.]+" + SETUP_SUFFIX + "$", _setup_c, "C per friction in the thesis' set-up"),
    (r"^C_(fpw|fpp|ratio_)", _friction, "the friction's effect on C"),
    (r"^phi_", _packing, "the packing fraction, below the thesis' 0.60"),
]
KINDS = {"definition": "not the thesis' quantity (now 'not comparable')",
         "set-up": "the short tube's set-up: the thesis' own set-up gives the thesis' result",
         "genuine": "genuine: the factors tested do not explain it",
         "open": "open: a factor it depends on is not yet varied"}


def cause_of(rows: Dict[str, Dict[str, object]], r: Dict[str, object]) -> Optional[Dict[str, str]]:
    for pattern, rule, theme in RULES:
        if re.search(pattern, r["id"]):
            return dict(rule(rows, r), theme=theme)
    return None


def assign_causes(rows: List[Dict[str, object]]) -> List[Dict[str, object]]:
    """Give every "not reproduced" row its cause (``cause``, ``cause_kind``); a definition turns
    the row "not comparable". Returns one entry per kind with its results (``themes``: result ->
    its row ids), for the map's opening list. A disagreement no rule covers gets kind "open" with
    the reason that its factors were not examined."""
    by_id = {r["id"]: r for r in rows}
    groups: Dict[str, Dict[str, List[str]]] = {}
    for r in rows:
        if r.get("verdict") != "not reproduced":
            continue
        c = cause_of(by_id, r) or dict(kind="open", text="no factor examined yet", theme=r["quantity"])
        r["cause"], r["cause_kind"] = c["text"], c["kind"]
        if c["kind"] == "definition":
            r["verdict_measured"] = r["verdict"]
            r["verdict"] = "not comparable"
        groups.setdefault(c["kind"], {}).setdefault(c["theme"], []).append(r["id"])
    return [dict(kind=k, meaning=KINDS[k], themes=groups[k], rows=[i for ids in groups[k].values() for i in ids])
            for k in ("genuine", "open", "set-up", "definition") if k in groups]
