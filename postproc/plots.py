"""Figures as PNG files (matplotlib Agg, headless), one function per figure.

Figures (PNG, matplotlib Agg backend — headless). One function per figure; each takes the
analysis results and an output path and returns the path."""
from __future__ import annotations

import math
from typing import Dict, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .beverloo import beverloo_mass_flow_rate  # noqa: E402
from .velocity import gaussian_profile  # noqa: E402
from .walls import janssen_wall_stress  # noqa: E402


def _label(run: Dict) -> str:
    do = run.get("orifice_diameter")
    w = run.get("mass_flow_rate")
    s = f"D_o = {do * 1e3:.2f} mm" if do is not None and math.isfinite(do) else run.get("name", "?")
    if w is not None:
        s += f", W = {w * 1e3:.2f} g/s"
    return s


def _save(fig, path: str) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _colors(n):
    return plt.cm.viridis(np.linspace(0.05, 0.9, max(n, 1)))


def flowrate(runs: Sequence[Dict], path: str) -> str:
    """Discharged mass M(t) with the steady window and the batch-means rate over it, per run."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for c, r in zip(_colors(len(runs)), runs):
        fr = r["flowrate"]
        t, m = fr["series"]["time"], fr["series"]["cumulative_mass"]
        ax.plot(t, m * 1e3, color=c, lw=1, label=_label(r))
        t0, t1 = fr["steady_window"]
        sel = (t >= t0) & (t < t1)
        if sel.any():
            tt = np.array([t0, t1])
            m0 = np.interp(t0, t, m)
            ax.plot(tt, (m0 + fr["mass_flow_rate"] * (tt - t0)) * 1e3, color=c, lw=2.5, alpha=0.5)
            ax.axvspan(t0, t1, color=c, alpha=0.05)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("discharged mass M(t) [g]")
    ax.set_title("Flow rate: thick lines = batch-means rate over the detected steady window")
    ax.legend(fontsize=7)
    return _save(fig, path)


def beverloo(bev: Dict, path: str) -> str:
    """Mass flow rate vs orifice diameter with the eq. 1 fit (excluded points hollow)."""
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    pts = bev["points"]
    groups = sorted({p["tube_diameter"] for p in pts})
    for c, D in zip(_colors(len(groups)), groups):
        g = [p for p in pts if p["tube_diameter"] == D]
        for inc, mk in ((True, "o"), (False, "s")):
            sel = [p for p in g if p["included"] == inc]
            if sel:
                ax.errorbar([p["orifice_diameter"] * 1e3 for p in sel], [p["mass_flow_rate"] * 1e3 for p in sel],
                            yerr=[p["mass_flow_rate_ci95"] * 1e3 for p in sel], fmt=mk, color=c,
                            mfc=c if inc else "none", capsize=3,
                            label=f"D_t = {D * 1e3:.2f} mm" + ("" if inc else " (un-choked, excluded)"))
        do = np.linspace(min(p["orifice_diameter"] for p in g) * 0.9, max(p["orifice_diameter"] for p in g) * 1.05, 200)
        first = D == groups[0]
        ax.plot(do * 1e3, beverloo_mass_flow_rate(do, bev["C"], bev["k"], g[0]["bulk_density"], g[0]["particle_diameter"],
                                                  bev["g"]) * 1e3, color=c, lw=1,
                label=(f"free fit: C = {bev['C']:.3f} ± {bev['C_ci95']:.3f}, k = {bev['k']:.2f} ± {bev['k_ci95']:.2f}"
                       + (f" (corr. {bev['C_k_correlation']:+.2f})" if bev.get("C_k_correlation") is not None else ""))
                if first else None)
        if bev.get("C_k_fixed") is not None:
            ax.plot(do * 1e3, beverloo_mass_flow_rate(do, bev["C_k_fixed"], bev["k_fixed"], g[0]["bulk_density"],
                                                      g[0]["particle_diameter"], bev["g"]) * 1e3, color=c, lw=1, ls="--",
                    label=(f"k fixed at {bev['k_fixed']:g}: C = {bev['C_k_fixed']:.3f} ± {bev['C_k_fixed_ci95']:.3f}"
                           if first else None))
    if bev.get("unchoked_orifice_diameter"):
        ax.axvline(bev["unchoked_orifice_diameter"] * 1e3, color="0.5", ls=":", label="un-choking")
    ax.set_xlabel("orifice diameter D_o [mm]")
    ax.set_ylabel("mass flow rate W [g/s]")
    ax.set_title(f"Beverloo (eq. 1): C = {bev['C']:.3f} ± {bev['C_ci95']:.3f}, k = {bev['k']:.2f} ± {bev['k_ci95']:.2f}",
                 fontsize=10)
    ax.legend(fontsize=7)
    return _save(fig, path)


def velocity_profiles(runs: Sequence[Dict], path: str) -> str:
    """Ring-averaged downward speed vs r/d with the eq. 22 fits."""
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for c, r in zip(_colors(len(runs)), runs):
        v = r["velocity"]
        prof, fit, d = v["profile"], v["gaussian"], r["particle_diameter"]
        src = " (ring samples)" if v.get("source") == "ring_samples" else ""
        ax.errorbar(prof["r"] / d, prof["velocity"], yerr=prof["velocity_ci95"], fmt="o", ms=3, color=c, capsize=2,
                    label=f"{_label(r)}{src}, R² = {fit['r2']:.3f}")
        if prof.get("fitted") is not None:       # eq. 22 through the ring kernel: what the rings measure
            ax.plot(prof["r"] / d, prof["fitted"], color=c, lw=1)
        else:
            rr = np.linspace(0, r["tube_radius"] - d / 2, 200)
            ax.plot(rr / d, gaussian_profile(rr, fit["A"], fit["B"], fit["Y"], fit["Z"]), color=c, lw=1)
        vm = v["characteristics"].get("mean_velocity_from_flow_rate")
        if vm:
            ax.axhline(vm, color=c, ls=":", lw=0.8)
    ax.set_xlabel("r / d")
    ax.set_ylabel("downward speed -v_z [m/s]")
    ax.set_title("Radial velocity profiles, eq. 22 fitted through the rings; dotted: W / (rho_b A)", fontsize=10)
    ax.legend(fontsize=7)
    return _save(fig, path)


def normalised_profiles(runs: Sequence[Dict], path: str) -> str:
    """Thesis Fig. 5.10: (V - V_slip)/(V_c - V_slip) vs r/d for all flow rates."""
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for c, r in zip(_colors(len(runs)), runs):
        v = r["velocity"]
        ch, fit, d = v["characteristics"], v["gaussian"], r["particle_diameter"]
        ax.plot(v["profile"]["r"] / d, v["profile"]["normalised"], "o", ms=3, color=c,
                label=f"{_label(r)}, band {ch['shear_band_thickness_d']:.2f} d")
        prof = v["profile"]
        if prof.get("fitted") is not None:
            ax.plot(prof["r"] / d, (np.asarray(prof["fitted"]) - ch["slip_velocity"]) /
                    (ch["centre_velocity"] - ch["slip_velocity"]), color=c, lw=1)
        band = ch.get("shear_band_thickness")
        if band and r.get("tube_radius"):          # the band, read off the profile, measured from the wall
            ax.axvline((r["tube_radius"] - band) / d, color=c, ls="--", lw=0.8)
    ax.set_xlabel("r / d")
    ax.set_ylabel("(V - V_slip) / (V_c - V_slip)")
    ax.set_title("Normalised velocity profiles (cf. thesis Fig. 5.10); dashed: the shear band's inner edge", fontsize=9)
    ax.legend(fontsize=7)
    return _save(fig, path)


def packing_profiles(entries: Sequence[Dict], path: str) -> str:
    """Radial packing fraction: exact sphere–annulus volumes of snapshots (lines) vs centroid
    counting (crosses), and the time average of ``/ring_samples`` with its interval (circles)."""
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for c, e in zip(_colors(len(entries)), entries):
        d = e["particle_diameter"]
        if e.get("packing"):
            ex, ce = e["packing"]["exact"], e["packing"]["centroid"]
            ax.step(np.r_[ex["r_lower"], ex["r_upper"][-1]] / d, np.r_[ex["phi"], ex["phi"][-1]], where="post", color=c,
                    label=f"{e['label']}: exact (snapshots), area-avg {ex['area_averaged']:.3f}")
            ax.plot(ce["r_mid"] / d, ce["phi"], "x", color=c, ms=4, label=f"{e['label']}: centroid counting")
        if e.get("rings"):
            pr = e["rings"]["profile"]
            mid = 0.5 * (np.asarray(pr["r_lower"]) + np.asarray(pr["r_upper"]))
            ax.errorbar(mid / d, pr["phi"], yerr=pr["phi_ci95"], fmt="o", ms=3, color=c, mfc="none", capsize=2,
                        label=f"{e['label']}: ring samples (time average), area-avg "
                              f"{e['rings']['packing']['area_averaged']:.3f}")
    ax.set_xlabel("r / d")
    ax.set_ylabel("packing fraction phi")
    ax.set_title("Radial packing fraction: exact volumes vs centroid counting", fontsize=10)
    ax.legend(fontsize=6)
    return _save(fig, path)


def wall_stress(entries: Sequence[Dict], path: str) -> str:
    """Wall normal and shear stress vs depth with the Janssen fits (eq. 24)."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.5))
    for c, e in zip(_colors(len(entries)), entries):
        w = e["walls"]
        p = w["profile"]
        a1.errorbar(p["depth"], p["normal_stress"], yerr=p["normal_stress_ci95"], fmt="o", ms=3, color=c, capsize=2,
                    label=e["label"])
        a2.errorbar(p["depth"], p["shear_stress"], yerr=p["shear_stress_ci95"], fmt="o", ms=3, color=c, capsize=2,
                    label=e["label"])
        j = w.get("janssen")
        if j:
            dd = np.linspace(0, float(np.max(p["depth"])), 200)
            a1.plot(dd, janssen_wall_stress(dd, j["mu_eff"], j["saturation_length"], w["bulk_density"], w["g"],
                                            e["tube_radius"], j["top_stress"]), color=c, lw=1)
    a1.set_xlabel("depth below the tube inlet [m]")
    a1.set_ylabel("wall normal stress sigma_w [Pa]")
    a1.set_title("Normal stress; lines: Janssen fit (eq. 24)", fontsize=10)
    a2.set_xlabel("depth below the tube inlet [m]")
    a2.set_ylabel("wall shear stress tau_w [Pa]")
    a2.set_title("Shear stress", fontsize=10)
    a1.legend(fontsize=7)
    return _save(fig, path)


def rheology(runs: Sequence[Dict], fit: Dict, path: str) -> str:
    """Thesis Fig. 5.15: mu_eff vs inertial number; quasi-static runs hollow."""
    from .rheology import mu_of_I
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for r in runs:
        I, mu = r.get("inertial_number"), r.get("mu_eff")
        if I is None or mu is None:
            continue
        qs = r.get("quasi_static")
        ax.errorbar([I], [mu], xerr=[[r.get("inertial_number_ci95") or 0]], yerr=[[r.get("mu_eff_ci95") or 0]],
                    fmt="o", color="C0", mfc="none" if qs else "C0", capsize=2)
        ax.annotate(f"{r['orifice_diameter'] * 1e3:.1f} mm", (I, mu), fontsize=6, xytext=(3, 3), textcoords="offset points")
    Is = [r["inertial_number"] for r in runs if r.get("inertial_number")]
    if fit.get("model") and Is:
        x = np.geomspace(min(Is) * 0.8, max(Is) * 1.2, 100)
        y = mu_of_I(x, fit["mu_s"], fit["mu_2"], fit["I_0"]) if fit["model"] == "jop2006" else fit["mu_0"] + fit["slope"] * x
        ax.plot(x, y, "k-", lw=1, label=f"mu(I) fit ({fit['model']})")
        ax.legend(fontsize=7)
    ax.set_xscale("log")
    ax.set_xlabel("inertial number I = gamma_w d / sqrt(P / rho_p)")
    ax.set_ylabel("mu_eff = tau_w / sigma_w (eq. 23)")
    ax.set_title("Effective wall friction vs inertial number (hollow: quasi-static)", fontsize=10)
    return _save(fig, path)


def contacts(rows: Sequence[Dict], path: str) -> str:
    """Thesis Fig. 5.20–5.21: contacts per wall area, area per contact, contact area per wall
    area vs mass flux (one series per particle diameter)."""
    fig, axs = plt.subplots(1, 3, figsize=(12, 4))
    ds = sorted({r["particle_diameter"] for r in rows})
    keys = (("contacts_per_area", "contacts per wall area [1/m²]"), ("area_per_contact", "area per contact [m²]"),
            ("contact_area_fraction", "contact area per wall area [-]"))
    for c, d in zip(_colors(len(ds)), ds):
        sel = sorted([r for r in rows if r["particle_diameter"] == d], key=lambda r: r.get("mass_flux") or 0)
        x = [r.get("mass_flux") or 0 for r in sel]
        for ax, (k, lab) in zip(axs, keys):
            ax.errorbar(x, [r[k] for r in sel], yerr=[r.get(k + "_ci95") or 0 for r in sel], fmt="o-", color=c,
                        capsize=2, label=f"d = {d * 1e6:.0f} µm")
            ax.set_ylabel(lab)
            ax.set_xlabel("mass flux W / A_t [kg/(m² s)] (0: static fill)")
    axs[0].legend(fontsize=7)
    fig.suptitle("Particle–wall contacts (cf. thesis Fig. 5.20–5.21)", fontsize=10)
    return _save(fig, path)


def waves_axial(w: Dict, label: str, path: str) -> str:
    """Thesis Fig. 5.25–5.27: axial profiles of phi and local flow rate: mean, ±std, min/max."""
    fig, axs = plt.subplots(1, 3, figsize=(13, 5), sharey=True)
    flow_lab = ("local mass flow rate q [g/s] (boundary crossings per "
                f"{w['flow_interval'] * 1e3:.3g} ms)" if w.get("flow_source") == "crossings" else
                "local mass flow rate q [g/s] (volume flux)")
    for ax, key, z, scale, lab in ((axs[0], "phi_stats", w["z"], 1.0, "packing fraction phi"),
                                   (axs[1], "flow_stats", w.get("flow_z", w["z"]), 1e3, flow_lab)):
        s = w[key]
        ax.plot(s["mean"] * scale, z, "k.-", ms=3, label="time mean")
        ax.errorbar(s["mean"] * scale, z, xerr=s["std"] * scale, fmt="none", ecolor="C0", capsize=2, label="± std")
        ax.hlines(z, s["min"] * scale, s["max"] * scale, color="C3", lw=0.6, label="min/max")
        ax.axvline(s["overall_mean"] * scale, color="k", ls=":", lw=0.8, label="overall mean")
        ax.set_xlabel(lab, fontsize=8)
    mb = w.get("mass_balance")
    if mb and mb.get("orifice_flow_rate") is not None:
        axs[1].axvline(mb["orifice_flow_rate"] * 1e3, color="C2", lw=0.8, label="orifice flow rate")
    for key, style, lab in (("axial_velocity_stats", "k.-", "slab mean (volume-weighted)"),
                            ("centreline_velocity_stats", "C1.-", "centre line (r < d)")):
        st = w.get(key)
        if st is not None and np.isfinite(st["mean"]).any():
            axs[2].plot(-st["mean"] * 1e3, w["z"], style, ms=3, label=lab)
            axs[2].fill_betweenx(w["z"], -(st["mean"] - st["std"]) * 1e3, -(st["mean"] + st["std"]) * 1e3,
                                 color=style[:2] if style[0] == "C" else "0.7", alpha=0.25, lw=0)
    axs[2].set_xlabel("downward axial velocity -v_z [mm/s] (mean, ± std)", fontsize=8)
    axs[0].set_ylabel("height above the orifice z [m]")
    for ax in axs:
        ax.legend(fontsize=7)
    fig.suptitle(f"Axial profiles, {label} (cf. thesis Fig. 5.25)", fontsize=10)
    return _save(fig, path)


def spacetime(w: Dict, label: str, path: str) -> str:
    """Space–time diagrams of the slab packing fraction and of the local flow rate."""
    two = w.get("flow_source") == "crossings"
    fig, axs = plt.subplots(1, 2 if two else 1, figsize=(12 if two else 8, 4.5), squeeze=False)
    ax = axs[0, 0]
    im = ax.pcolormesh(w["time"], w["z"], np.asarray(w["phi"]).T, shading="nearest", cmap="viridis")
    fig.colorbar(im, ax=ax, label="packing fraction phi")
    sp = w["speed"]
    ttl = "packing fraction"
    if sp.get("speed") is not None:
        ttl += f": wave speed {sp['speed']:+.3g} ± {sp['speed_ci95']:.2g} m/s ({sp['direction']})"
    ax.set_title(ttl, fontsize=9)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("height z [m]")
    if two:
        ax = axs[0, 1]
        q = np.asarray(w["flow"]) * 1e3
        im = ax.pcolormesh(w["flow_time"], w["flow_z"], q.T, shading="nearest", cmap="magma",
                           vmin=0, vmax=float(np.percentile(q, 99.5)) if q.size else None)
        fig.colorbar(im, ax=ax, label=f"local flow rate q [g/s] per {w['flow_interval'] * 1e3:.3g} ms")
        fsp = w["flow_speed"]
        ttl = "local flow rate (boundary crossings)"
        if fsp.get("speed") is not None:
            ttl += f": {fsp['speed']:+.3g} ± {fsp['speed_ci95']:.2g} m/s ({fsp['direction']})"
        ax.set_title(ttl, fontsize=9)
        ax.set_xlabel("time t [s]")
    fig.suptitle(f"Space–time diagrams, {label} (cf. thesis Fig. 5.23)", fontsize=10)
    return _save(fig, path)


def wave_noise_profiles(w: Dict, label: str, path: str) -> str:
    """Against counting noise, per height: the Fano factor of the crossing counts (1 =
    Poisson), max/mean of the local flow rate beside the Poisson median of the max, and the
    fraction of empty (stagnant) intervals beside exp(-lambda)."""
    c, z = w["counts"], w["flow_z"]
    fig, axs = plt.subplots(1, 3, figsize=(11, 4.5), sharey=True)
    axs[0].plot(c["fano"], z, "k.-", ms=3)
    axs[0].axvline(1.0, color="C0", ls="--", lw=0.8, label="Poisson (counting noise)")
    axs[0].set_xlabel("Fano factor var(n)/mean(n)")
    axs[1].plot(c["max_over_mean"], z, "k.-", ms=3, label="measured")
    axs[1].plot(c["max_over_mean_poisson"], z, "C0--", lw=0.8, label="Poisson, median of the max")
    axs[1].set_xlabel("max / mean of q")
    axs[2].plot(c["zero_fraction"], z, "k.-", ms=3, label="measured")
    axs[2].plot(c["zero_fraction_poisson"], z, "C0--", lw=0.8, label="Poisson exp(-lambda)")
    axs[2].set_xlabel("fraction of intervals without flow")
    axs[0].set_ylabel("height z [m]")
    for ax in axs:
        ax.legend(fontsize=7)
    fig.suptitle(f"Local flow fluctuations against counting noise, {label} "
                 f"(intervals of {w['flow_interval'] * 1e3:.3g} ms)", fontsize=10)
    return _save(fig, path)


def wave_frames(w: Dict, label: str, folder: str, n_frames: int = 60) -> list:
    """A movie-ready sequence (``frame_0000.png`` ...): the axial phi(z) and q(z) profiles at
    successive times beside the space–time diagram with a moving time cursor. Join them with
    e.g. ``ffmpeg -framerate 15 -i frame_%04d.png -pix_fmt yuv420p waves.mp4``."""
    import os
    os.makedirs(folder, exist_ok=True)
    t, z, phi = np.asarray(w["time"]), np.asarray(w["z"]), np.asarray(w["phi"])
    qt, qz, q = np.asarray(w["flow_time"]), np.asarray(w["flow_z"]), np.asarray(w["flow"]) * 1e3
    picks = np.linspace(0, t.size - 1, min(n_frames, t.size)).astype(int)
    paths = []
    qmax = float(np.percentile(q, 99.5)) if q.size else 1.0
    for k, i in enumerate(picks):
        fig, axs = plt.subplots(1, 3, figsize=(12, 4.5), gridspec_kw=dict(width_ratios=[1, 1, 2.2]))
        axs[0].plot(phi[i], z, "k-", lw=1)
        axs[0].set_xlim(float(np.percentile(phi, 0.5)), float(np.percentile(phi, 99.5)))
        axs[0].set_xlabel("phi")
        axs[0].set_ylabel("height z [m]")
        j = int(np.argmin(np.abs(qt - t[i]))) if qt.size else 0
        if q.size:
            axs[1].plot(q[j], qz, "C3-", lw=1)
            axs[1].set_xlim(0, qmax)
        axs[1].set_xlabel("q [g/s]")
        axs[2].pcolormesh(t, z, phi.T, shading="nearest", cmap="viridis")
        axs[2].axvline(t[i], color="w", lw=1.2)
        axs[2].set_xlabel("time t [s]")
        fig.suptitle(f"{label}: t = {t[i]:.3f} s", fontsize=10)
        paths.append(_save(fig, os.path.join(folder, f"frame_{k:04d}.png")))
    return paths
