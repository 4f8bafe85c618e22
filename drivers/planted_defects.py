"""Planted defects: each refactoring slip applied in a copy, and the tests that catch it.

A driver, plain Python; it never modifies the working tree.

    /usr/bin/python3 -m drivers.planted_defects [--defect NAME[,NAME...]] [--clean] [--keep]
        [--ref REV] [--workers N] [--fast] [--tests IDS] [--list] [--doc]

The copy holds the working tree's files (tracked and untracked, not ignored; ``runs/`` left
out), or with ``--ref REV`` the files of that commit (``git archive``). For each defect the
substitution must match exactly once (else the defect is reported ``stale``: the code moved
and the entry needs updating); the listed tests then run with the README's test command
restricted to those test ids (``/usr/bin/python3 -m pytest -q tests/x.py::name ...``; with
``--workers N`` also ``-n N --dist loadfile``) and the original file is put back before the
next defect (``--tests`` runs other tests instead of the listed ones: does an existing test
catch it too?). ``--clean`` first runs every listed test once on the unmodified copy: each must
pass there, or a "caught" would mean nothing. Output: one line per defect, ``caught`` with the
failing tests, or ``NOT caught``; exit status 0 when every defect run was caught (and the
clean run passed), 1 otherwise, 2 on bad arguments.

:data:`DEFECTS` is the list (``docs/verification.md``, section *Planted defects*, is its
description). Defects whose tests need the shared tiny fill (the ``tiny_sweep`` fixture, a
fill and two discharges: about two minutes) are marked ``slow``.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PYTHON = "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else sys.executable

SP = "tests/test_scene_physics.py"
RV = "tests/test_ring_volumes.py"


@dataclass(frozen=True)
class Defect:
    name: str
    path: str           # file, relative to the repository
    old: str            # exact text, must occur once
    new: str
    tests: Tuple[str, ...]
    what: str           # one line: the slip and what it does
    slow: bool = False  # its tests need the tiny_sweep fixture (a fill and two discharges)


DEFECTS: List[Defect] = [
    # ---------------------------------------------------------------- mass and friction (known before)
    Defect("particle_mass_10pct", "tubeflow/scenes/scenecore.py",
           "self.particle_mass = self.p.density * math.pi * self.p.particle_diameter ** 3 / 6.0",
           "self.particle_mass = 1.1 * self.p.density * math.pi * self.p.particle_diameter ** 3 / 6.0",
           (f"{SP}::test_crossing_masses_are_the_simulated_particles_mass",),
           "the scene's bookkeeping particle mass 10 % high (every W 10 % high)", slow=True),
    Defect("wall_pairs_get_particle_friction", "tubeflow/scenes/materials.py",
           'fric = _pairs(mat_p, mat_w, math.atan(p["friction_pp"]), math.atan(p["friction_pw"]))',
           'fric = _pairs(mat_p, mat_w, math.atan(p["friction_pp"]), math.atan(p["friction_pp"]))',
           (f"{SP}::test_contact_physics_without_rolling_friction",
            f"{SP}::test_contact_physics_with_rolling_friction"),
           "particle-wall pairs get mu_pp"),
    # ---------------------------------------------------------------- gravity
    Defect("gravity_sign", "tubeflow/scenes/scene.py",
           "-GRAVITY * math.cos(inc)), log=log)", "GRAVITY * math.cos(inc)), log=log)",
           (f"{SP}::test_free_fall_gives_g_downwards_in_the_vertical_tube",
            f"{SP}::test_free_fall_in_the_inclined_tube_is_g_rotated_about_x"),
           "the tube scene's gravity points up"),
    Defect("gravity_size", "tubeflow/scenes/scene.py",
           "-GRAVITY * math.cos(inc)), log=log)", "-1.1 * GRAVITY * math.cos(inc)), log=log)",
           (f"{SP}::test_free_fall_gives_g_downwards_in_the_vertical_tube",
            f"{SP}::test_free_fall_in_the_inclined_tube_is_g_rotated_about_x"),
           "the tube scene's gravity 10 % strong"),
    Defect("gravity_constant", "tubeflow/core/params.py",
           "GRAVITY = 9.81", "GRAVITY = 9.18",
           (f"{SP}::test_free_fall_gives_g_downwards_in_the_vertical_tube",),
           "the package's g constant mistyped (-6.4 %, scene and analysis alike)"),
    Defect("gravity_degrees", "tubeflow/scenes/scene.py",
           'inc = math.radians(p["tube_inclination"])', 'inc = p["tube_inclination"]',
           (f"{SP}::test_free_fall_in_the_inclined_tube_is_g_rotated_about_x",),
           "the inclination taken as radians: gravity rotated by 30 rad instead of 30 deg"),
    Defect("gravity_sign_scenecore", "tubeflow/scenes/scenecore.py",
           "gravity: Tuple[float, float, float] = (0.0, 0.0, -GRAVITY)",
           "gravity: Tuple[float, float, float] = (0.0, 0.0, GRAVITY)",
           (f"{SP}::test_free_fall_under_the_heap_scene_engines_gives_g",),
           "the scene core's default gravity (heap, contact verification) points up"),
    # ---------------------------------------------------------------- orifice
    Defect("orifice_radius_is_diameter", "tubeflow/scenes/geometry.py",
           "area_preserving_radius(0.5 * orifice_diameter, n_hole)", "area_preserving_radius(orifice_diameter, n_hole)",
           (f"{SP}::test_orifice_hole_measured_on_the_plate_has_the_orifice_area",),
           "the hole's radius set to D_o (the hole twice as wide)"),
    Defect("orifice_opened_with_its_radius", "tubeflow/scenes/scene.py",
           "self.geometry.open_orifice(self.walls, orifice_diameter, self.mat_w)",
           "self.geometry.open_orifice(self.walls, 0.5 * orifice_diameter, self.mat_w)",
           (f"{SP}::test_the_discharged_plate_has_the_orifice_area",),
           "the discharge opens the plate with the radius where the diameter is expected", slow=True),
    # ---------------------------------------------------------------- wall material
    Defect("plate_gets_particle_material", "tubeflow/scenes/scene.py",
           "self.geometry.open_orifice(self.walls, orifice_diameter, self.mat_w)",
           "self.geometry.open_orifice(self.walls, orifice_diameter, self.mat_p)",
           (f"{SP}::test_filled_and_discharged_walls_have_the_wall_material",),
           "the tube has the wall material, the plate the particles' (mu_pp on the plate)", slow=True),
    Defect("plug_gets_particle_material", "tubeflow/scenes/geometry.py",
           "material=wall_material, color=PLUG_COLOR", "material=0, color=PLUG_COLOR",
           (f"{SP}::test_every_wall_facet_of_every_group_has_the_wall_material",),
           "the fill's plug built with material 0 (the particles') instead of the wall material"),
    # ---------------------------------------------------------------- rolling friction
    Defect("rolling_cap_binds_on_walls", "tubeflow/scenes/materials.py",
           "Ig2_Facet_Sphere_ScGeom(hertzian=True)", "Ig2_Facet_Sphere_ScGeom()",
           (f"{SP}::test_contact_physics_with_rolling_friction",),
           "facets not hertzian: the p-w rolling moment is capped (plastic rolling friction on walls) "
           "and the wall contact radius changes"),
    Defect("rolling_law_when_off", "tubeflow/scenes/materials.py",
           'rolling = p["rolling_friction_pp"] > 0', 'rolling = p["rolling_friction_pp"] >= 0',
           (f"{SP}::test_contact_physics_without_rolling_friction",),
           "the rolling-moment law switched on for every pair although rolling friction is off"),
    # ---------------------------------------------------------------- re-insertion
    Defect("reinsertion_overlap_check_skipped", "tubeflow/core/insertion.py",
           "            if g < gap:\n                return\n", "",
           (f"{SP}::test_reinserted_particles_keep_the_clearance_to_every_particle_and_wall",
            "tests/test_core_geometry.py::test_reinsertion_layer_positions_are_free_and_inside"),
           "a re-insertion candidate is accepted without its gap check"),
    Defect("reinsertion_neighbours_dropped", "tubeflow/scenes/feed.py",
           "r, r_wall, npos, tr.radii[near], gap,", "r, r_wall, np.zeros((0, 3)), np.zeros(0), gap,",
           (f"{SP}::test_reinserted_particles_keep_the_clearance_to_every_particle_and_wall",),
           "the feed checks a candidate only against the particles it re-inserts in the same call"),
    # ---------------------------------------------------------------- ring volumes
    Defect("ring_volume_by_centre", "tubeflow/core/coarse.py",
           "solid_volume=V.sum(axis=0),", "solid_volume=np.bincount(ring, weights=V.sum(axis=1), minlength=n_r),",
           (f"{RV}::test_a_sphere_on_the_axis_is_split_over_the_rings_it_straddles",
            f"{RV}::test_an_off_axis_sphere_is_split_as_monte_carlo_says"),
           "the scene's ring sample puts each sphere's whole volume in its centre's ring"),
    Defect("ring_profile_by_centre", "postproc/packing.py",
           'method: str = "exact", polygon_sides', 'method: str = "centroid", polygon_sides',
           (f"{RV}::test_postproc_packing_profile_splits_a_straddling_sphere_by_default",),
           "postproc's snapshot profile counts by centre by default"),
    # ---------------------------------------------------------------- steady window vs warm-up
    Defect("window_before_warmup_scene", "tubeflow/scenes/scene.py",
           "t_start=self.t_estimate_start, t_end=t_end)", "t_start=0.0, t_end=t_end)",
           (f"{SP}::test_steady_window_starts_after_the_warm_up_in_the_summary",),
           "the scene's summary measures the flow rate from the opening, warm-up included", slow=True),
    Defect("window_before_warmup_postproc", "postproc/flowrate.py",
           "and warm > t_open:", "and warm < t_open:",
           (f"{SP}::test_steady_window_starts_after_the_warm_up_in_postproc",),
           "postproc ignores the run's warm-up end", slow=True),
]
BY_NAME: Dict[str, Defect] = {d.name: d for d in DEFECTS}


# ----------------------------------------------------------------------------- the copy
def _git(*args: str, cwd: str = ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout


def make_copy(dest: str, ref: Optional[str] = None) -> None:
    """The repository's files into ``dest``: the working tree (tracked + untracked, not ignored,
    without ``runs/``) or, with ``ref``, that commit's files."""
    os.makedirs(dest, exist_ok=True)
    if ref:
        archive = subprocess.run(["git", "archive", "--format=tar", ref], cwd=ROOT, capture_output=True, check=True)
        tar_path = os.path.join(dest, ".archive.tar")
        with open(tar_path, "wb") as fh:
            fh.write(archive.stdout)
        with tarfile.open(tar_path) as tf:
            tf.extractall(dest)
        os.remove(tar_path)
        return
    files = _git("ls-files", "-z", "--cached", "--others", "--exclude-standard").split("\0")
    for rel in files:
        if not rel or rel.startswith("runs/"):
            continue
        src = os.path.join(ROOT, rel)
        if not os.path.isfile(src):        # deleted in the working tree
            continue
        dst = os.path.join(dest, rel)
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        shutil.copy2(src, dst)


# ----------------------------------------------------------------------------- running tests
_RESULT = re.compile(r"^(FAILED|ERROR) (\S+)")


def run_tests(copy: str, tests: Sequence[str], workers: int = 0, timeout: float = 1800) -> Tuple[int, List[str], str]:
    """(pytest exit status, failing/erroring test ids, output tail) of ``tests`` in ``copy``."""
    cmd = [PYTHON, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rfE"]
    if workers:
        cmd += ["-n", str(workers), "--dist", "loadfile"]
    cmd += list(tests)
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop("YADE_BATCH", None)
    proc = subprocess.run(cmd, cwd=copy, capture_output=True, text=True, timeout=timeout, env=env)
    failed = []
    for line in proc.stdout.splitlines():
        m = _RESULT.match(line.strip())
        if m and m.group(2) not in failed:
            failed.append(m.group(2))
    return proc.returncode, failed, (proc.stdout + proc.stderr)[-2500:]


def apply(copy: str, defect: Defect) -> Optional[str]:
    """Write the defect into the copy; returns the original text (None: stale, no unique match)."""
    path = os.path.join(copy, defect.path)
    if not os.path.isfile(path):
        return None
    with open(path) as fh:
        text = fh.read()
    if text.count(defect.old) != 1:
        return None
    with open(path, "w") as fh:
        fh.write(text.replace(defect.old, defect.new))
    return text


def restore(copy: str, defect: Defect, text: str) -> None:
    with open(os.path.join(copy, defect.path), "w") as fh:
        fh.write(text)


def check_defect(copy: str, defect: Defect, workers: int = 0) -> Dict[str, object]:
    original = apply(copy, defect)
    if original is None:
        return dict(name=defect.name, verdict="stale", failed=[], detail=f"{defect.old!r} not found once in {defect.path}")
    t0 = time.time()
    try:
        rc, failed, tail = run_tests(copy, defect.tests, workers)
    finally:
        restore(copy, defect, original)
    if rc == 1 and failed:
        verdict = "caught"
    elif rc == 0:
        verdict = "NOT caught"
    else:
        verdict = "error"           # collection/usage error: the test command fails, but not by a test
    return dict(name=defect.name, verdict=verdict, failed=failed, rc=rc, seconds=time.time() - t0,
                detail="" if verdict == "caught" else tail)


# ----------------------------------------------------------------------------- the list in the docs
DOC_BEGIN = "<!-- planted-defects:begin (written by python3 -m drivers.planted_defects --doc) -->"
DOC_END = "<!-- planted-defects:end -->"
DOC_PATH = os.path.join(ROOT, "docs", "verification.md")


def _code(text: str) -> str:
    """Inline code in a markdown table cell (newlines shown as \\n, | escaped)."""
    text = text.replace("\n", "\\n").replace("|", "\\|")
    return f"`{text}`" if text else "(deleted)"


def doc_section() -> str:
    """The *Planted defects* section of docs/verification.md, from :data:`DEFECTS`."""
    lines = [DOC_BEGIN, "## Planted defects", "",
             "Slips a refactoring could make, each written as one exact text substitution, and the "
             "test that fails when it is planted (each passes on the clean tree; all are in the README's "
             "test command). Check them all with `/usr/bin/python3 -m drivers.planted_defects --clean` "
             "(a temporary copy of the repository; `--fast` leaves out the defects marked *slow*, whose "
             "tests need the shared tiny fill, about 2 min each; `--defect NAME` one of them). The "
             "measuring tests are in `tests/test_scene_physics.py` (small YADE scripts that read the "
             "physics back from the simulation: free-fall g, the hole on the plate's facets, every "
             "facet's material, the contact physics, gaps measured on the bodies, the real discharge's "
             "window and crossing masses) and `tests/test_ring_volumes.py` (exact sphere-ring splits "
             "against analytic and Monte Carlo answers).", "",
             "| defect | file | substitution (old -> new) | what it does | tests that fail with it |",
             "|---|---|---|---|---|"]
    for d in DEFECTS:
        tests = "<br>".join(f"`{x}`" for x in d.tests)
        lines.append(f"| `{d.name}`{' (slow)' if d.slow else ''} | `{d.path}` | {_code(d.old)} -> {_code(d.new)} "
                     f"| {d.what} | {tests} |")
    lines += ["", "Rolling friction on walls is by design, not a defect: YADE's Hertz-Mindlin law takes one "
              "(k_r, eta) for all pairs, so with rolling friction on, particle-wall contacts get the same "
              "rolling stiffness as particle-particle ones, and on hertzian facets the cap never binds "
              "(`test_contact_physics_with_rolling_friction` pins both, rows `rolling_pw` above). "
              "The defects in that area are a cap that binds on walls (facets not hertzian) and a "
              "moment law switched on with rolling friction off.", DOC_END, ""]
    return "\n".join(lines)


def write_doc(path: str = DOC_PATH) -> None:
    """Replace the section between the markers in ``path`` (or append it), keeping the rest."""
    text = open(path).read() if os.path.exists(path) else ""
    section = doc_section()
    if DOC_BEGIN in text and DOC_END in text:
        head, rest = text.split(DOC_BEGIN, 1)
        tail = rest.split(DOC_END, 1)[1].lstrip("\n")
        text = head + section + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section
    with open(path + ".tmp", "w") as fh:
        fh.write(text)
    os.replace(path + ".tmp", path)


# ----------------------------------------------------------------------------- main
def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.planted_defects", description=__doc__.splitlines()[0])
    ap.add_argument("--defect", default="", help="comma-separated defect names (default: all)")
    ap.add_argument("--fast", action="store_true", help="only the defects whose tests do not need the tiny fill")
    ap.add_argument("--clean", action="store_true", help="first run the listed tests on the unmodified copy")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy (its path is printed)")
    ap.add_argument("--ref", default=None, help="copy this commit's files instead of the working tree")
    ap.add_argument("--workers", type=int, default=0, help="pytest-xdist workers (-n N --dist loadfile); 0: none")
    ap.add_argument("--tests", default="", help="comma-separated test ids (or files) to run instead of each "
                                                 "defect's own list: does another test catch it?")
    ap.add_argument("--list", action="store_true", help="print the defects and exit")
    ap.add_argument("--doc", action="store_true", help="write the list into docs/verification.md (its "
                                                      "'Planted defects' section) and exit")
    args = ap.parse_args(argv)
    if args.list:
        for d in DEFECTS:
            print(f"{d.name:36s} {d.path:24s} {'slow ' if d.slow else ''}{d.what}")
            print(f"{'':36s} {d.old!r} -> {d.new!r}")
            for t in d.tests:
                print(f"{'':36s}   {t}")
        return 0
    if args.doc:
        write_doc()
        print(f"wrote the planted-defects section of {DOC_PATH}")
        return 0
    names = [n for n in args.defect.split(",") if n]
    unknown = [n for n in names if n not in BY_NAME]
    if unknown:
        print(f"unknown defect(s) {', '.join(unknown)}; known: {', '.join(BY_NAME)}", file=sys.stderr)
        return 2
    chosen = [BY_NAME[n] for n in names] if names else list(DEFECTS)
    if args.tests:
        override = tuple(x for x in args.tests.split(",") if x)
        chosen = [Defect(d.name, d.path, d.old, d.new, override, d.what, d.slow) for d in chosen]
    if args.fast:
        chosen = [d for d in chosen if not d.slow]
    if args.workers < 0:
        print("--workers must be >= 0", file=sys.stderr)
        return 2
    # a terminated run still removes its copy (the finally below)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    copy = tempfile.mkdtemp(prefix="tubeflow-defects-")
    ok = True
    try:
        make_copy(copy, args.ref)
        print(f"copy of {'commit ' + args.ref if args.ref else 'the working tree'} in {copy}", flush=True)
        if args.clean:
            tests = sorted({t for d in chosen for t in d.tests})
            rc, failed, tail = run_tests(copy, tests, args.workers)
            print(f"clean tree: {len(tests)} listed tests {'pass' if rc == 0 else 'FAIL: ' + ', '.join(failed)}",
                  flush=True)
            if rc != 0:
                print(tail)
                ok = False
        for d in chosen:
            res = check_defect(copy, d, args.workers)
            line = f"{d.name:36s} {res['verdict']}"
            if res["failed"]:
                line += " by " + ", ".join(res["failed"])
                passed = [x for x in d.tests if not any(fid == x or fid.startswith(x + "[") or fid.startswith(x + "::")
                                                        for fid in res["failed"])]
                if passed and res["verdict"] == "caught":
                    line += "; listed but passed: " + ", ".join(passed)
            if "seconds" in res:
                line += f"  ({res['seconds']:.0f} s)"
            print(line, flush=True)
            if res["verdict"] != "caught":
                ok = False
                if res["detail"]:
                    print("    " + res["detail"].replace("\n", "\n    "))
    finally:
        if args.keep:
            print(f"kept {copy}")
        else:
            shutil.rmtree(copy, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
