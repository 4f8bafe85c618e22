"""Draws the thesis figure map's figures from its computed rows (matplotlib Agg).

The thesis figure map's figures (a driver, plain Python, matplotlib Agg): the Beverloo curves
(Figs. 5.18-5.19), C against friction, the velocity profiles, the Janssen profile and the contact
figures, drawn from :func:`drivers.thesis.figure_map.compute`'s result and the stored records.
"""
from __future__ import annotations

import math
import os
from typing import Dict, List, Optional, Sequence

import numpy as np

from drivers.thesis.cases import FIGURES, FRICTION_SWEEPS, GROUPS, record_ok, sweep_suffix
from postproc.beverloo import beverloo_mass_flow_rate
from tubeflow.core.params import GRAVITY


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(plt, fig, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def figure_beverloo(result: Dict[str, object], path: str, groups: Sequence[str], title: str) -> Optional[str]:
    """One thesis Beverloo figure (5.18: tube diameters, 5.19: particle sizes) for ``groups``.
    Left: W against D_o with each group's free fit through its choked points (x: left out) and
    the thesis' curve (C = 0.75, k = 1.5, phi 0.6). Right: the collapse eq. 1 predicts, each
    run's C at k = 1.5, W / (rho_b sqrt(g) (D_o - 1.5 d)^2.5), against D_o / d: one flat line at
    0.75 if the thesis holds for every group (its error bar is the run's W interval)."""
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4.2))
    any_ = False
    thesis_drawn: Dict[float, tuple] = {}
    for name in groups:
        e = result["groups"].get(name)
        b = e.get("beverloo") if isinstance(e, dict) else None
        if not b or not b.get("available"):
            continue
        pts = b["points"]
        x = np.array([p["orifice_diameter"] for p in pts])
        y = np.array([p["mass_flow_rate"] for p in pts])
        h = np.array([p["mass_flow_rate_ci95"] for p in pts])
        inc = np.array([p["included"] for p in pts], dtype=bool)
        line = ax.errorbar(x * 1e3, y * 1e3, yerr=h * 1e3, fmt="o", ms=4, capsize=2, label=GROUPS[name].label)
        colour = line[0].get_color()
        ax.plot(x[inc] * 1e3, np.array([p["beverloo_prediction"] for p in pts])[inc] * 1e3, "-", color=colour, lw=1)
        ax.plot(x[~inc] * 1e3, y[~inc] * 1e3, "x", color="k", ms=7)
        any_ = True
        rho_b, d = b.get("bulk_density"), GROUPS[name].overrides.get("particle_diameter")
        if rho_b and d:
            lo, hi, _ = thesis_drawn.get(d, (math.inf, 0.0, 0.0))
            thesis_drawn[d] = (min(lo, x.min()), max(hi, x.max()), rho_b / (b.get("packing_fraction") or 0.6))
            scale = beverloo_mass_flow_rate(x, 1.0, 1.5, rho_b, d)      # eq. 1 with C = 1: W / scale = C
            ax2.errorbar(x[inc] / d, y[inc] / scale[inc], yerr=h[inc] / scale[inc], fmt="o", ms=4, capsize=2, color=colour,
                         label=f"{GROUPS[name].label}: C(k = 1.5) = {b['C_k_fixed']:.3g} +- {b['C_k_fixed_ci95']:.2g}"
                         if b.get("C_k_fixed") is not None else GROUPS[name].label)
            ax2.plot(x[~inc] / d, y[~inc] / scale[~inc], "x", color=colour, ms=7)
    if not any_:
        plt.close(fig)
        return None
    for d, (lo, hi, rho_p) in thesis_drawn.items():
        # the thesis' curve (C = 0.75, k = 1.5) at phi = 0.6 of the same particles
        xs = np.linspace(max(2.0 * d, 0.95 * lo), 1.02 * hi, 80)
        ax.plot(xs * 1e3, beverloo_mass_flow_rate(xs, 0.75, 1.5, 0.6 * rho_p, d) * 1e3, "--", color="0.5", lw=1,
                label=f"thesis: C = 0.75, k = 1.5, phi 0.6 (d = {d * 1e6:.0f} um)")
    ax.set_xlabel("orifice diameter D_o (mm)")
    ax.set_ylabel("mass flow rate W (g/s)")
    ax.set_yscale("log")
    ax.legend(fontsize=6)
    ax.set_title(title, fontsize=9)
    ax2.axhline(0.75, ls="--", color="0.5", lw=1, label="thesis C = 0.75")
    ax2.set_xlabel("D_o / d")
    ax2.set_ylabel("W / (rho_b sqrt(g) (D_o - 1.5 d)^2.5)")
    ax2.set_title("eq. 1's collapse at k = 1.5 (x: un-choked, not fitted)", fontsize=9)
    ax2.legend(fontsize=6)
    fig.tight_layout()
    return _save(plt, fig, path)


def figure_friction(result: Dict[str, object], path: str) -> Optional[str]:
    """Left: C with k held per friction; right: the paired C ratio to the sweep's lowest friction."""
    plt = _plt()
    fig, (ax, axr) = plt.subplots(1, 2, figsize=(10, 4))
    any_ = False
    sweeps = [(key, label, thesis, tube, sweep_suffix(base_name), ("o-", "^-", "v-")[i % 3])
              for key, label, thesis in (("C_vs_friction_pw", "mu_pw (mu_pp 0.8)", [(0.1, 1.15), (0.9, 0.69)]),
                                         ("C_vs_friction_pp", "mu_pp (mu_pw 0.5)", [(0.3, 0.95), (0.8, 0.77)]))
              for i, (tube, (base_name, _o)) in enumerate(FRICTION_SWEEPS.items())]
    thesis_drawn = set()
    for key, label, thesis, tube, sfx, fmt in sweeps:
        c = result["groups"].get(key + sfx, {}).get("curve", [])
        pts = [p for p in c if p.get("available")]
        prs = [(p["mu"], p["paired_ratio_to_lowest"]) for p in c if (p.get("paired_ratio_to_lowest") or {}).get("available")]
        if pts or prs:
            any_ = True
        color = "C0" if "_pw" in key else "C1"
        draw_thesis = key not in thesis_drawn and bool(pts or prs)
        if pts:
            ax.errorbar([p["mu"] for p in pts], [p["C"] for p in pts], yerr=[p["C_ci95"] for p in pts], fmt=fmt,
                        capsize=2, color=color, label=f"package: {label}, D = {tube}")
        if prs:
            axr.errorbar([m for m, _ in prs], [r["value"] for _, r in prs], yerr=[r["ci95"] for _, r in prs],
                         fmt=fmt, capsize=2, color=color, label=f"package: {label}, D = {tube}")
        if draw_thesis:
            thesis_drawn.add(key)
            ax.plot(*zip(*thesis), "s--", color=color, mfc="none", label=f"thesis: {label}")
            axr.plot([thesis[0][0], thesis[1][0]], [1.0, thesis[1][1] / thesis[0][1]], "s--", color=color,
                     mfc="none", label=f"thesis: {label}")
    if not any_:
        plt.close(fig)
        return None
    ax.set_xlabel("friction coefficient")
    ax.set_ylabel("Beverloo C (k held)")
    ax.legend(fontsize=7)
    axr.set_xlabel("friction coefficient")
    axr.set_ylabel("C / C(lowest friction), paired per orifice")
    axr.axhline(1.0, color="0.7", lw=0.8)
    axr.legend(fontsize=7)
    return _save(plt, fig, path)


def figure_profiles(recs: Dict[str, List[Dict[str, object]]], path: str,
                    groups: Sequence[str] = ("D5000_d600", "D7747_d600", "D10922_d600", "D7747_d600_L75")) -> Optional[str]:
    """Normalised ring velocity profiles of each group's runs, one panel per group, as the
    thesis' Fig. 5.10: (v - v_slip) / (v_centre - v_slip) against the distance from the wall in
    d, with v_centre the axis ring and v_slip the wall ring (the shear band's own, postproc.
    velocity.shear_band); the run's band is marked on its curve (a filled marker at the band's
    distance from r_s = R - d/2)."""
    have = [g for g in groups if any((r.get("profiles") or {}).get("velocity") for r in recs.get(g, []))]
    if not have:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(have), figsize=(4.2 * len(have), 3.6), squeeze=False)
    for ax, g in zip(axes[0], have):
        for r in recs[g]:
            v = (r.get("profiles") or {}).get("velocity")
            if not v or not record_ok(r):
                continue
            R = 0.5 * r["run"]["tube_diameter"]
            d = r["run"]["particle_diameter"]
            vel = np.array([np.nan if x is None else x for x in v["velocity"]], float)
            ci = np.array([np.nan if x is None else x for x in v["velocity_ci95"]], float)
            vc, vs = vel[0], vel[-1]
            if not (np.isfinite(vc) and np.isfinite(vs)) or vc - vs <= 0:
                continue
            x = (R - np.asarray(v["r"], float)) / d
            line = ax.errorbar(x, (vel - vs) / (vc - vs), yerr=ci / (vc - vs), fmt=".-", ms=3, lw=0.8, capsize=1,
                               label=f"D_o {r['orifice_diameter'] * 1e3:.1f} mm, W {r['run']['mass_flow_rate'] * 1e3:.2g} g/s")
            band = r["run"].get("shear_band_thickness_d") if r["run"].get("shear_band_definition") else None
            if band is not None and np.isfinite(band):
                xb = 0.5 + band
                ax.plot([xb], [np.interp(xb, x[::-1], ((vel - vs) / (vc - vs))[::-1])], "o", ms=5,
                        color=line[0].get_color())
        ax.set_xlabel("distance from the wall (R - r) / d")
        ax.set_ylabel("(v - v_slip) / (v_centre - v_slip)")
        ax.set_title(GROUPS[g].label if g in GROUPS else g, fontsize=9)
        ax.legend(fontsize=6)
    return _save(plt, fig, path)


def figure_janssen(recs: Dict[str, List[Dict[str, object]]], path: str, group: str = "D7747_d600_L75") -> Optional[str]:
    """Wall normal stress vs depth along the 75 mm tube with the fitted eq. 24 per run."""
    from postproc.walls import janssen_wall_stress
    rs = [r for r in recs.get(group, []) if record_ok(r) and (r.get("profiles") or {}).get("walls")]
    if not rs:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for r in rs:
        w = r["profiles"]["walls"]
        z = np.asarray(w["depth"], float)
        s = np.array([np.nan if x is None else x for x in w["normal_stress"]], float)
        h = np.array([np.nan if x is None else x for x in w["normal_stress_ci95"]], float)
        e = ax.errorbar(z * 1e3, s, yerr=h, fmt="o", ms=3, capsize=2,
                        label=f"W {r['run']['mass_flow_rate'] * 1e3:.3g} g/s")
        j = r["run"].get("janssen") or {}
        if j.get("mu_eff") and j.get("saturation_length"):
            zz = np.linspace(0, z.max(), 100)
            ax.plot(zz * 1e3, janssen_wall_stress(zz, j["mu_eff"], j["saturation_length"], r["run"]["bulk_density"], GRAVITY,
                                                  0.5 * r["run"]["tube_diameter"], j.get("top_stress") or 0.0),
                    "-", color=e[0].get_color(), lw=1, label="fit from the tube top, sigma_0 free")
        if j.get("free_surface_mu_eff") and j.get("free_surface_saturation_length"):
            top = r["run"]["tube_length"] - j["free_surface_height"]
            zz = np.linspace(top, z.max(), 100)
            ax.plot(zz * 1e3, janssen_wall_stress(zz - top, j["free_surface_mu_eff"], j["free_surface_saturation_length"],
                                                  r["run"]["bulk_density"], GRAVITY, 0.5 * r["run"]["tube_diameter"]),
                    "--", color=e[0].get_color(), lw=1, label="eq. 24 from the free surface (dotted)")
            ax.axvline(top * 1e3, color=e[0].get_color(), lw=0.6, ls=":")
    ax.set_xlabel("depth below the tube top (mm)")
    ax.set_ylabel("wall normal stress (Pa)")
    ax.set_title("Janssen (eq. 24), D = 7.747 mm, L = 75 mm", fontsize=9)
    ax.legend(fontsize=7)
    return _save(plt, fig, path)


def figure_contacts(recs: Dict[str, List[Dict[str, object]]], path: str,
                    groups: Sequence[str] = ("D7747_d600", "D7747_d475", "D7747_d300", "D5000_d600", "D10922_d600")) -> Optional[str]:
    """Wall contacts per area and area per contact vs flow rate, per group."""
    have = [g for g in groups if any(record_ok(r) and (r["run"].get("contacts") or {}).get("contacts_per_area") for r in recs.get(g, []))]
    if not have:
        return None
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    for g in have:
        rs = [r for r in recs[g] if record_ok(r) and (r["run"].get("contacts") or {}).get("contacts_per_area")]
        W = [r["run"]["mass_flow_rate"] * 1e3 for r in rs]
        c = [r["run"]["contacts"] for r in rs]
        a1.errorbar(W, [x["contacts_per_area"] for x in c], yerr=[x.get("contacts_per_area_ci95") or 0 for x in c],
                    fmt="o-", ms=3, capsize=2, label=GROUPS[g].label if g in GROUPS else g)
        a2.errorbar(W, [x["area_per_contact"] for x in c], yerr=[x.get("area_per_contact_ci95") or 0 for x in c],
                    fmt="o-", ms=3, capsize=2, label=GROUPS[g].label if g in GROUPS else g)
    a1.set_xlabel("W (g/s)")
    a1.set_ylabel("wall contacts per area (1/m²)")
    a2.set_xlabel("W (g/s)")
    a2.set_ylabel("area per contact at E = 2 MPa (m²)")
    a1.legend(fontsize=6)
    return _save(plt, fig, path)


def write_figures(result: Dict[str, object], docs: str) -> List[Optional[str]]:
    """Every figure of the map into ``docs`` (None for a figure without data)."""
    made = [figure_beverloo(result, os.path.join(docs, "beverloo_tube_diameter.png"), FIGURES["beverloo_tube_diameter"],
                            "Fig. 5.18: tube diameters, d = 600 um"),
            figure_beverloo(result, os.path.join(docs, "beverloo_particle_size.png"), FIGURES["beverloo_particle_size"],
                            "Fig. 5.19: particle sizes, D = 7.747 mm"),
            figure_friction(result, os.path.join(docs, "C_vs_friction.png")),
            figure_profiles(result["records"], os.path.join(docs, "velocity_profiles.png")),
            # Figs. 5.11-5.12: the same profiles for the particle sizes in the 7.747 mm tube
            figure_profiles(result["records"], os.path.join(docs, "velocity_profiles_particle_size.png"),
                            groups=("D7747_d300", "D7747_d475", "D7747_d600")),
            figure_janssen(result["records"], os.path.join(docs, "janssen.png")),
            figure_contacts(result["records"], os.path.join(docs, "contacts.png"))]
    return made
