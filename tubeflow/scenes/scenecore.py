"""The skeleton every YADE scene shares: engines, materials, callbacks, guards and outputs.

Runs inside YADE.

A scene is a *geometry* (a small object that builds its facets and knows its volumes and
areas, e.g. :class:`tubeflow.scenes.geometry.TubeGeometry`) plus its *stages* (methods that set the
engines with :meth:`SceneCore.run_stage` and decide when a stage is done). Everything else
lives here, once:

* the engine list, one readable place: ``ForceResetter``, ``InsertionSortCollider`` (label
  ``collider``), the contact law's ``InteractionLoop`` (:mod:`tubeflow.scenes.materials`),
  ``NewtonIntegrator`` (label ``newton``), then the scene's extra engines (e.g. a
  ``TranslationEngine``), then its labelled ``PyRunner`` callbacks;
* callback registration: a ``PyRunner`` calls ``tf_call('<label>')``, the one dispatcher this
  module installs in ``__main__``; the callable behind each label is registered here, so no
  scene writes into ``__main__`` itself;
* the guards (:meth:`SceneCore.check_guards`: energy blow-up, overlap, leak, particle count)
  and :meth:`SceneCore.abort`, which records the status and pauses the run;
* the settle rule shared by fills (:meth:`SceneCore.settle_rule`);
* the sample writer with provenance (:meth:`SceneCore.open_writer`), particle snapshots;
* checkpoints written as a consistent pair (a state file with a unique name, then the JSON that
  names it, then the older state is deleted: a kill at any moment leaves the last good pair);
* summaries (:meth:`SceneCore.finish`) and the scene exit statuses (:data:`tubeflow.core.schema.GUARD_STATUSES`).
"""
from __future__ import annotations

import json
import math
import os
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from yade import O, utils
from yade.wrapper import (Bo1_Facet_Aabb, Bo1_Sphere_Aabb, ForceResetter, InsertionSortCollider,
                          NewtonIntegrator, PyRunner, VTKRecorder)

from tubeflow.scenes import materials

from tubeflow.core import h5io, params as P, provenance
from tubeflow.core.runfiles import (CorruptFileError, StateError, check_output_folder, file_fingerprint, output_problem, read_json,
                       state_reserve_bytes, unwritable_error, unwritable_reason, verify_state_file, write_json)
from tubeflow.core.timestep import choose_time_step, free_fall_velocity
from tubeflow.scenes.tracking import ParticleSet

GRAVITY = P.GRAVITY

_CALLBACKS: Dict[str, Callable[[], None]] = {}


def _dispatch(label: str) -> None:
    _CALLBACKS[label]()


def _install_dispatcher() -> None:
    """The one write into ``__main__``: PyRunner commands run there and call ``tf_call``."""
    import __main__
    __main__.tf_call = _dispatch


def pause_after_step() -> None:
    """Stop the running loop once the current step is complete: every stage rule, guard and
    checkpoint callback stops the simulation with this, never with ``O.pause()``. Measured with
    YADE 2023.02a on a 2-core machine: ``O.pause()`` inside a PyRunner lets ``O.run(N, True)`` return
    in the main thread while the step's later engines are still running, so the main thread's
    summary, sample-file flush or checkpoint raced the remaining callbacks (a flush saw a table
    buffer emptied under it: "Can't broadcast (0,) -> (344,)", about one run in three once a
    runner followed the guard). ``O.stopAtIter`` is checked by the loop itself after the step."""
    O.stopAtIter = O.iter + 1


class SceneAbort(RuntimeError):
    """An invariant was violated outside a callback; ``status`` says which."""

    def __init__(self, status: str, message: str):
        super().__init__(f"{status}: {message}")
        self.status = status


class SceneCore:
    """State and services shared by every scene; a scene subclasses it and adds its stages.

    ``p`` is the resolved parameter dict (validated by :func:`tubeflow.core.params.resolve`); it is
    held as a frozen typed view (``self.p.name`` or ``self.p["name"]``, an unknown name raises
    :class:`tubeflow.core.params.ParameterError`). ``fall_height`` sets the characteristic impact
    velocity of the time step (eq. 19-20) unless ``impact_velocity`` is given.
    """

    log_tag = "tubeflow"

    def __init__(self, p: Dict, out_dir: str, fall_height: float, specs: Optional[List[P.Spec]] = None,
                 gravity: Tuple[float, float, float] = (0.0, 0.0, -GRAVITY), log=None):
        self.p = P.typed(p, specs)
        self.out = out_dir
        self.log = log or (lambda msg: print(msg, flush=True))
        self.radius = 0.5 * self.p.particle_diameter
        velocity = self.p.impact_velocity or free_fall_velocity(fall_height, GRAVITY)
        self.dtinfo = choose_time_step(self.radius, self.p.young_modulus, self.p.poisson_ratio, self.p.density,
                                       velocity, self.p.dt_safety)
        self.dt = self.dtinfo["dt"]
        self.gravity = tuple(gravity)
        self.particle_mass = self.p.density * math.pi * self.p.particle_diameter ** 3 / 6.0
        self.status, self.message, self.stop_reason = "running", "", ""
        self.stage, self.stage_t0 = "", 0.0
        self.stage_times: Dict[str, float] = {}
        self.writer: Optional[h5io.SampleWriter] = None
        self.max_overlap_seen, self.n_samples, self.snapshot_rows = 0.0, 0, 0
        self.settle_ratio = float("inf")
        self.mat_p: Optional[int] = None
        self.mat_w: Optional[int] = None
        self.pending_state_error: Optional[StateError] = None
        _install_dispatcher()

    # ------------------------------------------------------------------ small utilities
    def say(self, msg: str) -> None:
        self.log(f"[{self.log_tag}] {msg}")

    def steps(self, seconds: float) -> int:
        """A period in steps (at least one)."""
        return max(1, int(round(seconds / self.dt)))

    def kinetic_energy_ratio(self, kinetic_energy: float, n_particles: int) -> float:
        """Kinetic energy per particle / (m g d): the settle and rest criteria's measure."""
        return kinetic_energy / (max(1, n_particles) * self.particle_mass * GRAVITY * self.p.particle_diameter)

    # ------------------------------------------------------------------ world and engines
    def new_world(self, wall_young_modulus: float) -> None:
        """An empty simulation with the two materials (particle, wall) and the fixed time step."""
        O.reset()
        self.mat_p, self.mat_w = materials.add_materials(self.p, wall_young_modulus)
        O.dt = self.dt

    def runner(self, label: str, callback: Callable[[], None], period_steps: int) -> PyRunner:
        """A labelled PyRunner that calls ``callback`` every ``period_steps`` steps."""
        _CALLBACKS[label] = callback
        return PyRunner(command=f"tf_call({label!r})", iterPeriod=int(period_steps), label=label)

    def set_engines(self, damping: float, runners: Sequence[PyRunner] = (), extra: Sequence = ()) -> None:
        """The engine list of every scene (see the module docstring)."""
        O.engines = [
            ForceResetter(),
            InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Facet_Aabb()],
                                  verletDist=self.p.verlet_distance_fraction * self.radius, label="collider"),
            materials.interaction_loop(self.p, self.mat_p, self.mat_w),
            NewtonIntegrator(gravity=self.gravity, damping=damping, label="newton"),
        ] + list(extra) + list(runners)

    @staticmethod
    def vtk_recorders(folder: str, period_steps: int) -> List[VTKRecorder]:
        """ParaView output by YADE's own ``VTKRecorder``: ``folder/spheres.<iter>.vtu`` (positions,
        radii, velocities, ids) every ``period_steps`` steps, and the walls once
        (``folder/walls-facets.<iter>.vtu``, the first step of the stage)."""
        os.makedirs(folder, exist_ok=True)
        return [VTKRecorder(fileName=os.path.join(folder, "spheres-"), recorders=["spheres", "velocity", "ids"],
                            iterPeriod=int(period_steps), label="vtk_spheres"),
                VTKRecorder(fileName=os.path.join(folder, "walls-"), recorders=["facets"], iterPeriod=1, nDo=1,
                            label="vtk_walls")]

    def physics_only(self) -> None:
        """Drop the extra engines and callbacks (keep the four physics engines)."""
        O.engines = O.engines[:4]

    def run_stage(self, stage: str, damping: float, runners: Sequence[PyRunner] = (), extra: Sequence = (),
                  max_steps: int = 10 ** 9) -> None:
        """Set the engines and run until a callback pauses (stage done or a guard fired)."""
        self.stage, self.stop_reason, self.stage_t0 = stage, "", O.time
        self.set_engines(damping, runners, extra)
        O.run(max_steps, True)
        self.stage_times[stage] = self.stage_times.get(stage, 0.0) + O.time - self.stage_t0
        self.raise_state_error()

    # ------------------------------------------------------------------ guards
    def abort(self, status: str, message: str) -> None:
        """Record the first violated invariant and pause; no result is written for the run."""
        if self.status == "running":
            self.status, self.message = status, message
            self.say(f"ABORT {status}: {message}")
        pause_after_step()

    @staticmethod
    def read_overlaps_pp() -> float:
        """Largest particle-particle overlap / d (YADE's maxOverlapRatio is u_N / r)."""
        return 0.5 * float(utils.maxOverlapRatio())

    @staticmethod
    def read_kinetic_energy() -> float:
        return float(utils.kineticEnergy())

    def check_guards(self, kinetic_energy: float, kinetic_energy_limit: float, overlap_pp: float,
                     overlap_pw: float, n_outside: int = 0, leak_what: str = "the walls",
                     counted: Optional[Tuple[int, int]] = None) -> bool:
        """The invariants every sample checks, in this order: kinetic energy finite and below
        its limit, overlaps below ``max_overlap_fraction`` d, no centre beyond the walls, and
        (``counted`` = (YADE's sphere count, the scene's)) no particle lost. Aborts on the first
        violation and returns False."""
        self.max_overlap_seen = max(self.max_overlap_seen, overlap_pp, overlap_pw)
        worst = max(overlap_pp, overlap_pw)
        if not math.isfinite(kinetic_energy) or kinetic_energy > kinetic_energy_limit:
            self.abort("unstable_energy", f"kinetic energy {kinetic_energy:.4g} J exceeds {kinetic_energy_limit:.4g} J "
                                          f"(energy_blowup_factor * N m g H)")
        elif worst > self.p.max_overlap_fraction:
            self.abort("unstable_overlap", f"overlap {worst:.4g} d exceeds max_overlap_fraction="
                                           f"{self.p.max_overlap_fraction} (particle-particle {overlap_pp:.3g} d, "
                                           f"particle-wall {overlap_pw:.3g} d)")
        elif n_outside:
            self.abort("leak", f"{n_outside} particle centre(s) beyond {leak_what}")
        elif counted is not None and counted[0] != counted[1]:
            self.abort("conservation_violated", f"YADE holds {counted[0]} spheres, the tracker {counted[1]}")
        return self.status == "running"

    def settle_rule(self, ratio: float, threshold: float, done_reason: str = "settled", min_time: float = 0.02) -> None:
        """Stage done when the kinetic-energy ratio is below ``threshold`` (after ``min_time``),
        or give up after ``settle_time_max`` (``stop_reason`` says which)."""
        self.settle_ratio = ratio
        t = O.time - self.stage_t0
        if t >= min_time and ratio < threshold:
            self.stop_reason = done_reason
            pause_after_step()
        elif t >= self.p.settle_time_max:
            self.stop_reason = "settle_time_max"
            pause_after_step()

    # ------------------------------------------------------------------ output
    def provenance(self, stage: str, run_hash: str, extra: Dict) -> Dict:
        prov = provenance.basic()
        prov.update(parameters_json=json.dumps(self.p.as_dict(), sort_keys=True), seed=self.p.seed,
                    stage=stage, fill_hash=run_hash, threads=int(O.numThreads))
        for k in ("dt", "dt_rayleigh", "dt_hertz", "dt_travel", "dt_safety", "dt_limiting"):
            prov[k] = self.dtinfo[k]
        prov.update(extra)
        return prov

    def open_writer(self, path: str, stage: str, geometry: Dict, arrays: Dict, run_hash: str,
                    extra_provenance: Dict, n_segments: int = 0, n_slabs: int = 0, n_rings: int = 0,
                    tables: Optional[Sequence[str]] = None) -> None:
        """The run's ``samples.h5`` (SWMR, versioned schema); none when ``record`` is off."""
        if "record" in self.p.keys() and not self.p.record:
            self.writer = None
            return
        self.writer = h5io.SampleWriter(path, stage=stage, n_segments=n_segments, n_slabs=n_slabs, n_rings=n_rings,
                                        geometry=geometry, geometry_arrays=arrays, tables=tables,
                                        provenance=self.provenance(stage, run_hash, extra_provenance))

    def write_snapshot(self, particles: ParticleSet, t: float) -> None:
        """All particles' positions, velocities and radii as one snapshot."""
        if self.writer is None:
            return
        pos, vel = particles.read_full()
        n = len(pos)
        self.writer.add_rows("snapshots", id=particles.ids, x=pos[:, 0], y=pos[:, 1], z=pos[:, 2],
                             vx=vel[:, 0], vy=vel[:, 1], vz=vel[:, 2], radius=particles.radii)
        self.writer.add_row("snapshot_index", step=O.iter, time=t, start=self.snapshot_rows, count=n)
        self.snapshot_rows += n
        self.writer.flush()

    def state_error(self, error: StateError) -> None:
        """Inside a callback: record a state error (full disk, read-only folder) and pause;
        the stage's main loop raises it once the step is done (:meth:`raise_state_error`)."""
        if self.pending_state_error is None:
            self.pending_state_error = error
        pause_after_step()

    def check_space(self, folder: str, n_particles: int) -> bool:
        """At every sample: room for the next state in ``folder``? Else :meth:`state_error`."""
        try:
            check_output_folder(folder, state_reserve_bytes(n_particles))
        except StateError as exc:
            self.state_error(exc)
            return False
        return True

    def raise_state_error(self) -> None:
        """After ``O.run``: close the sample file (everything up to now is kept) and raise the
        recorded state error, if any."""
        if self.pending_state_error is None:
            return
        if self.writer is not None:
            self.writer.close()
            self.writer = None
        raise self.pending_state_error

    @staticmethod
    def save_state(path: str) -> Dict[str, object]:
        """``O.save`` to a temporary name, then rename (O.save writes in place); returns the
        file's size and SHA-256 (:func:`tubeflow.core.runfiles.file_fingerprint`), recorded beside
        it and checked before it is loaded. A full disk or a read-only folder raises
        :class:`tubeflow.core.runfiles.StateError` and leaves the earlier file as it was."""
        tmp = path + ".tmp.yade.gz"
        check_output_folder(os.path.dirname(os.path.abspath(path)), state_reserve_bytes(len(O.bodies)) // 2)
        try:
            O.save(tmp)
            fingerprint = file_fingerprint(tmp)
            os.replace(tmp, path)
        except (OSError, RuntimeError) as exc:
            if os.path.exists(tmp):
                os.remove(tmp)
            reason = unwritable_reason(exc) or output_problem(os.path.dirname(os.path.abspath(path)), 1 << 20)
            if reason:
                raise unwritable_error(path, reason) from None
            raise
        return fingerprint

    def finish(self, summary_path: str, summary: Dict, writer_attrs: Dict) -> Dict:
        """Close the sample file with its final status and write the summary (atomically)."""
        if self.writer is not None:
            self.writer.close(writer_attrs)
        write_json(summary_path, summary)
        return summary

    # ------------------------------------------------------------------ checkpoints
    def write_checkpoint(self, run_dir: str, t: float, state: Dict) -> None:
        """A restart point as a consistent pair: the YADE state under a new name
        (``checkpoint_<step>.yade.gz``), the table lengths in the sample file, then
        ``checkpoint.json`` naming that state with its size and SHA-256 (atomic rename), then
        the older state is deleted. A kill at any moment leaves a JSON whose state file exists
        and matches; :func:`verify_checkpoint` checks the pair before a resume uses it."""
        name = f"checkpoint_{O.iter}.yade.gz"
        old = read_checkpoint(run_dir, missing_ok=True)
        fingerprint = self.save_state(os.path.join(run_dir, name))
        if self.writer is not None:
            h5io.checkpoint_row(self.writer, O.iter, t, name)
            state = dict(state, table_lengths=self.writer.table_lengths())
        state = dict(state, **fingerprint, step=O.iter, time=t, state_file=name,
                     runner_iter_last={e.label: e.iterLast for e in O.engines if isinstance(e, PyRunner)})
        write_json(os.path.join(run_dir, "checkpoint.json"), state)
        if old and old.get("state_file") and old["state_file"] != name:
            try:
                os.remove(os.path.join(run_dir, old["state_file"]))
            except FileNotFoundError:
                pass

    @staticmethod
    def restore_runner_grid(runners: Sequence[PyRunner], iter_last: Optional[Dict[str, int]]) -> None:
        """Keep resumed PyRunners on the uninterrupted run's grid (a fresh PeriodicEngine
        re-bases iterLast on its first call; firstIterRun pins it)."""
        for r in runners:
            if iter_last and r.label in iter_last:
                r.iterLast = iter_last[r.label]
                r.firstIterRun = iter_last[r.label] + r.iterPeriod


def restart_hint(run_dir: str) -> str:
    """What to do when a run folder's state cannot be used (nothing is deleted for you)."""
    return (f"nothing was changed: move or delete {run_dir} to run this case again from its filled state "
            f"(or restore the file from a copy and resume)")


def read_checkpoint(run_dir: str, missing_ok: bool = False) -> Optional[Dict]:
    """The run's ``checkpoint.json`` (None if absent and ``missing_ok``); invalid JSON raises
    :class:`tubeflow.core.runfiles.CorruptFileError`."""
    path = os.path.join(run_dir, "checkpoint.json")
    if not os.path.exists(path):
        if missing_ok:
            return None
        raise FileNotFoundError(f"no checkpoint in {run_dir!r} (checkpoint.json); cannot resume")
    ck = read_json(path, fix=restart_hint(run_dir))
    if not isinstance(ck, dict) or not ck.get("state_file"):
        raise CorruptFileError(f"{path} is corrupt: it names no state file; {restart_hint(run_dir)}")
    return ck


def verify_checkpoint(run_dir: str, ck: Dict) -> str:
    """The checkpoint's state file, checked before use (size and SHA-256 recorded when it was
    written, else a full gzip read); raises :class:`tubeflow.core.runfiles.CorruptFileError`."""
    path = os.path.join(run_dir, ck["state_file"])
    verify_state_file(path, ck, restart_hint(run_dir))
    return path


class Timer:
    """Wall and CPU seconds since construction, plus what earlier runs of a resumed discharge spent
    up to their last checkpoint (``wall_before``, ``cpu_before``). ``cpu_complete`` is False when
    a resumed run's checkpoint did not carry its CPU seconds (written before they were stored):
    ``cpu`` then counts this run only."""

    def __init__(self, wall_before: float = 0.0, cpu_before: Optional[float] = 0.0):
        self.wall0, self.cpu0, self.wall_before = time.time(), time.process_time(), wall_before
        self.cpu_complete = cpu_before is not None
        self.cpu_before = cpu_before or 0.0

    @property
    def wall(self) -> float:
        return self.wall_before + time.time() - self.wall0

    @property
    def cpu(self) -> float:
        return self.cpu_before + time.process_time() - self.cpu0
