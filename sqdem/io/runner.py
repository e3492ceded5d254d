"""Running a case: the schedule of thermo lines, VTK frames and checkpoints around
``Simulation.run``, progress on the terminal, and resuming from the latest checkpoint.

Output folder layout::

    DIR/thermo.csv                     one line per thermo interval (THERMO_COLUMNS)
    DIR/walls.csv                      the force and torque on each wall, at the same steps
    DIR/particles.pvd, DIR/vtk/*.vtp   superquadric surfaces (ParaView time series)
    DIR/centres.pvd,   DIR/vtk/*.vtu   particle centres
    DIR/checkpoints/checkpoint_*.npz   the latest checkpoints (sqdem.io.checkpoint)
    DIR/prepare.json                   the [prepare] protocol's result (when the case has one)
    DIR/flow.csv                       the mass on one side of the [analysis] flow plane, per thermo line
    DIR/analysis/step_N.json, ...      the end state's [analysis] measurements (sqdem.io.analyze)

All events fall on whole steps counted from the case's start (step 0), so a resumed run
writes the same lines, frames and checkpoints as an uninterrupted one. A case's [prepare]
protocol (sqdem.prepare) runs first, in a fresh run; the case's steps follow it (the run
ends at the protocol's steps plus the case's). During the protocol a checkpoint is written
at the first increment on or after each checkpoint step, holding the protocol's counters
(its extra array PREPARE_EXTRA), so that --resume continues the protocol bit for bit.

Under ``mpiexec -n P`` every rank runs the Runner: rank 0 writes the thermo and the .pvd
series; each rank writes its own particles' VTK piece (``vtk/centres_{step}_p{rank}.vtu``,
listed as the parts of one time step in the .pvd) and its own checkpoint part
(sqdem.io.checkpoint), so no frame or checkpoint passes through one rank's memory.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from ..analysis import mass_on_side
from ..health import HealthError
from ..materials import Material
from ..mpi import launched_rank
from . import checkpoint, textdump
from .analyze import FLOW_FILE, analyze_simulation
from .atomic import atomic_file
from .case import Case, build
from .plot import THERMO_COLUMNS

__all__ = ["Runner", "THERMO_COLUMNS"]

#: the extra array of a checkpoint written during a [prepare] protocol: its counters (JSON)
PREPARE_EXTRA = "prepare"


def _every(value: int | None, steps: int, count: int) -> int:
    return value if value is not None else max(1, steps // count)


class Runner:
    """Runs a validated case into ``out_dir``; ``resume`` continues from its latest
    checkpoint. ``stop_step`` (default: the case's last step) ends the run early at that
    step, counted from the case's start."""

    def __init__(self, case: Case, out_dir: str | Path | None = None, resume: bool = False,
                 stop_step: int | None = None, progress: bool | None = None, quiet: bool = False) -> None:  # fmt: skip
        self.case = case
        out = case.data["output"]
        self.out_dir = Path(out_dir or out["dir"] or f"{case.name}_output")
        self.end_step = case.steps if stop_step is None else min(int(stop_step), case.steps)
        if self.end_step < 0:
            raise ValueError(f"--steps = {stop_step} is out of range: it must be >= 0")
        self.protocol = case.data["prepare"]["protocol"]
        self.frame_every = _every(out["frame_every"], case.steps, 50)
        self.thermo_every = _every(out["thermo_every"], case.steps, 100)
        self.checkpoint_every = _every(out["checkpoint_every"], case.steps, 10)
        self.dumps = case.data["dumps"]
        self.analysis = case.data["analysis"]
        self._types: np.ndarray | None = None  # the dumps' atom type per material
        self.keep = out["keep_checkpoints"]
        self.progress = sys.stderr.isatty() if progress is None else progress
        self.quiet = quiet
        self.series = None
        self._walls_series = None  # walls.pvd: the mesh walls
        self._wall_mark = (time.perf_counter(), 0)
        self.rank = 0
        self._resume_prepare: dict | None = None  # the protocol's counters, resumed mid-protocol
        if resume:
            found = checkpoint.latest_readable_checkpoint(self.out_dir)
            if found is None:
                raise ValueError(f"--resume: no readable checkpoint in {self.out_dir / 'checkpoints'}")
            config = checkpoint.read_config(found)
            self.sim = build(case, insert=False, box=config["box"] if self.protocol == "compress" else None)
            if config != self.sim.config():
                diff = sorted(k for k in config if config[k] != self.sim.config().get(k))
                raise ValueError(f"--resume: {found} was written by a different case (differs in {', '.join(diff)})")
            extra = checkpoint.restore(self.sim, found)
            if PREPARE_EXTRA in extra:  # stopped during the protocol: it goes on from there
                self._resume_prepare = json.loads(str(extra[PREPARE_EXTRA]))
            elif self.protocol != "none":  # the steps follow the protocol's
                try:
                    self.end_step += int(json.loads((self.out_dir / "prepare.json").read_text())["step"])
                except (OSError, ValueError, KeyError):
                    raise ValueError(f"--resume: {self.out_dir / 'prepare.json'} (the [prepare] protocol's result) "
                                     "is missing or unreadable") from None  # fmt: skip
            self.rank = self.sim.comm.rank
            if self.rank == 0:
                checkpoint.remove_leftovers(found.parent)
                self._truncate_outputs()
            self.sim.comm.any(False)  # no rank writes before rank 0 has tidied up
        else:
            if launched_rank() == 0:  # (before the simulation exists: the ranks' files must not be removed after)
                self._clear_outputs()
            self.sim = build(case)
            self.rank = self.sim.comm.rank
            self.sim.comm.any(False)  # every rank waits until the folder is clean

    # -- files ------------------------------------------------------------------------------
    def _clear_outputs(self) -> None:
        """A fresh run replaces the files an earlier run left in the folder."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        for name in ("thermo.csv", "walls.csv", "particles.pvd", "centres.pvd", "prepare.json", FLOW_FILE):
            (self.out_dir / name).unlink(missing_ok=True)
        for sub in ("vtk", "checkpoints", "analysis"):
            shutil.rmtree(self.out_dir / sub, ignore_errors=True)
        for spec in self.case.data["dumps"]:
            textdump.truncate_after(self.out_dir, spec, -1)

    def _truncate_outputs(self) -> None:
        """On resume: drop thermo lines and frames written after the checkpoint."""
        step = self.sim.step
        for path in (self.out_dir / "thermo.csv", self.out_dir / "walls.csv", self.out_dir / FLOW_FILE):
            if not path.exists():
                continue
            rows = list(csv.reader(io.StringIO(path.read_text())))
            # (a line torn by a crash has too few fields and is dropped)
            whole = [r for r in rows[1:] if rows and len(r) == len(rows[0])]
            kept = [rows[0]] + [r for r in whole if int(r[1]) <= step] if rows else []
            with atomic_file(path, "w") as fh:
                fh.write("".join(",".join(r) + "\n" for r in kept))
        for spec in self.dumps:
            textdump.truncate_after(self.out_dir, spec, step)
        from .vtk import PvdSeries

        if (self.out_dir / "walls.pvd").exists():
            self._walls_series = PvdSeries(self.out_dir / "walls.pvd", existing=True)
            self._walls_series.truncate_after(self.sim.time)
        if (self.out_dir / "particles.pvd").exists():
            self.series = {}
            for key in ("particles", "centres"):
                pvd = self.out_dir / f"{key}.pvd"
                if pvd.exists():
                    s = PvdSeries(pvd, existing=True)
                    s.truncate_after(self.sim.time)
                    self.series[key] = s

    def _thermo(self) -> str:
        """Collective; rank 0 writes the line (and returns it, others return "")."""
        sim = self.sim
        now = time.perf_counter()
        t0, s0 = self._wall_mark
        per_step = (now - t0) / (sim.step - s0) if sim.step > s0 else 0.0
        self._wall_mark = (now, sim.step)
        trans, rot = sim.kinetic_energy()
        totals = sim.totals()
        values = (sim.time, sim.step, totals["particles"], trans, rot, totals["contacts"], sim.max_overlap_ratio(),
                  totals["fallbacks"], totals["lost"], per_step, totals["rank_min"], totals["rank_max"])  # fmt: skip
        loads = sim.wall_loads() if len(sim.walls) else None
        flow = self._flow()
        if self.rank != 0:
            return ""
        if loads is not None:
            self._wall_loads(loads)
        if flow is not None:
            path = self.out_dir / FLOW_FILE
            new = not path.exists()
            with open(path, "a") as fh:
                fh.write(("time,step,mass_on_side_kg\n" if new else "") + f"{sim.time:.10g},{sim.step},{flow:.10g}\n")
        line = ",".join(f"{v:.10g}" if isinstance(v, float) else str(v) for v in values)
        path = self.out_dir / "thermo.csv"
        new = not path.exists()
        with open(path, "a") as fh:
            if new:
                fh.write(",".join(THERMO_COLUMNS) + "\n")
            fh.write(line + "\n")
        ranks = f"  per rank {totals['rank_min']}-{totals['rank_max']}" if sim.comm.parallel else ""
        return (f"step {sim.step:>9d}  t {sim.time:.5g} s  N {totals['particles']}{ranks}  KE {trans:.4g} + "
                f"{rot:.4g} J  contacts {values[5]}  max overlap {values[6]:.3g}  fallbacks {values[7]}  lost "
                f"{values[8]}  {per_step * 1e3:.3g} ms/step")  # fmt: skip

    def _flow(self) -> float | None:
        """The mass (kg) on the [analysis] flow plane's normal side now (collective), or None
        without a flow plane."""
        a = self.analysis
        if a["flow_point"] is None:
            return None
        s, sim = self.sim.store, self.sim
        x = sim.domain.wrapped(s.array("x"))  # (between re-neighbourings a centre may be past a periodic face)
        return float(sim.comm.sum(mass_on_side(x, s.array("mass"), a["flow_point"], a["flow_normal"])))

    def _wall_loads(self, loads) -> None:
        """One line of walls.csv: time, step, then each wall's force on it (N) and torque
        about its reference point (N m), walls in the case's order (planes, then cylinders, then meshes)."""
        path = self.out_dir / "walls.csv"
        new = not path.exists()
        with open(path, "a") as fh:
            if new:
                names = [f"wall{k}_{c}" for k in range(len(loads)) for c in ("fx", "fy", "fz", "tx", "ty", "tz")]
                fh.write(",".join(["time", "step", *names]) + "\n")
            fh.write(",".join([f"{self.sim.time:.10g}", str(self.sim.step)] + [f"{v:.10g}" for v in loads.ravel()])
                     + "\n")  # fmt: skip

    def _frame(self) -> None:
        from .vtk import add_pieces, write_frame

        out, sim = self.case.data["output"], self.sim
        self._write_meshes()
        if not sim.comm.parallel:
            self.series = write_frame(self.out_dir, sim.step, sim.time, sim.frame(), self.series,
                                      resolution=out["resolution"], surfaces=out["surfaces"])  # fmt: skip
            return
        write_frame(self.out_dir, sim.step, sim.time, sim.frame(local=True), resolution=out["resolution"],
                    surfaces=out["surfaces"], piece=sim.comm.rank)  # fmt: skip
        sim.comm.any(False)  # every piece is on disk before the series lists it
        if self.rank == 0:
            self.series = add_pieces(self.out_dir, sim.step, sim.time, self.series, out["surfaces"], sim.comm.size)

    def _dump(self, due: list[dict]) -> None:
        """The text dumps ``due`` now (collective: the rows are gathered to rank 0)."""
        sim = self.sim
        rows = textdump.dump_rows(sim, self._material_types())
        if rows is None:
            return
        box = (sim.domain.lo, sim.domain.hi)
        for spec in due:
            textdump.write_frame(self.out_dir, spec, sim.step, box, sim.domain.periodic, rows)

    def _material_types(self) -> np.ndarray:
        """Per material of the simulation: its LIGGGHTS atom type (a deck's materials are
        named typeT...), else its index plus 1; worked out again only when materials were
        added."""
        import re

        if self._types is not None and len(self._types) == len(self.sim.materials):
            return self._types
        named = {Material(**m): n for n, m in self.case.data["materials"].items()}
        types = []
        for k, material in enumerate(self.sim.materials):
            found = re.match(r"type(\d+)", named.get(material, ""))
            types.append(int(found.group(1)) if found else k + 1)
        self._types = np.array(types, dtype=np.int64)
        return self._types

    def _write_meshes(self) -> None:
        """Rank 0: the mesh walls where they are now, vtk/walls_STEP.vtp in walls.pvd."""
        from ..walls import MeshWall
        from .vtk import PvdSeries, write_walls_vtp

        sim = self.sim
        meshes = [(k, *w.surface(sim.time)) for k, w in enumerate(sim.walls.walls) if isinstance(w, MeshWall)]
        if not meshes or self.rank != 0:
            return
        path = write_walls_vtp(self.out_dir / "vtk" / f"walls_{sim.step:08d}.vtp", meshes, time=sim.time,
                               step=sim.step)  # fmt: skip
        if self._walls_series is None:
            self._walls_series = PvdSeries(self.out_dir / "walls.pvd", existing=(self.out_dir / "walls.pvd").exists())
        self._walls_series.add(sim.time, [path.relative_to(self.out_dir)])

    def _checkpoint(self, extra: dict | None = None) -> None:
        folder = self.out_dir / "checkpoints"
        checkpoint.write_checkpoint(checkpoint.checkpoint_path(folder, self.sim.step), self.sim, extra)
        if self.rank != 0:
            return
        old = sorted(p for p in folder.glob("checkpoint_*.npz") if checkpoint.is_main_file(p))
        for p in old[: -self.keep]:
            p.unlink(missing_ok=True)  # the main file first: the checkpoint no longer exists, then its parts
            for part in folder.glob(f"{p.stem}.part*.npz"):
                part.unlink(missing_ok=True)

    def _prepare(self) -> dict:
        """Run the case's [prepare] protocol (sqdem.prepare) and write its result, with the
        step it ended at, to prepare.json; the case's steps then follow."""
        from .. import prepare

        p, sim = self.case.data["prepare"], self.sim
        given = {k: p[k] for k in ("rate", "keep") if p[k] is not None}  # (else the protocol's own defaults)
        done = [sim.step // self.checkpoint_every]  # the checkpoint steps passed

        def pause(counters: dict) -> None:  # a checkpoint at the first increment on or after each checkpoint step
            if sim.step // self.checkpoint_every > done[0]:
                done[0] = sim.step // self.checkpoint_every
                self._checkpoint({PREPARE_EXTRA: np.array(json.dumps(counters))})

        resumable = {"pause": pause, "resume": self._resume_prepare}
        kinetic = {} if p["kinetic"] is None else {"kinetic": p["kinetic"]}
        if p["protocol"] == "grow":
            rule = None if p["pressure"] is None else prepare.JammingRule(p["pressure"], **kinetic)
            result = prepare.grow(sim, given.get("rate", prepare.GROWTH_RATE), p["every"], p["target_solid_fraction"],
                                  rule, p["max_steps"], p["hold_mass"], **resumable)  # fmt: skip
        elif p["protocol"] == "compress":
            rule = prepare.PressureRule(p["tolerance"], **kinetic)
            result = prepare.compress(sim, p["pressure"], p["axes"], every=p["every"], rule=rule,
                                      max_steps=p["max_steps"], **given, **resumable)  # fmt: skip
        else:
            result = prepare.jamming_point(sim, **given, **resumable)
        result = {"protocol": p["protocol"], "step": sim.step, "time_s": sim.time} | result
        if self.rank == 0:
            with atomic_file(self.out_dir / "prepare.json", "w") as fh:
                json.dump(result, fh, indent=1)
        return result

    # -- the loop ----------------------------------------------------------------------------
    def run(self) -> None:
        sim = self.sim
        bar = None
        if self.progress and self.rank == 0:
            from tqdm import tqdm

            bar = tqdm(total=self.end_step, initial=sim.step, unit="step", dynamic_ncols=True, file=sys.stderr)
        say = bar.write if bar is not None else print
        if self.quiet or self.rank != 0:

            def say(_line: str) -> None:
                pass

        fresh = sim.step == 0 or self._resume_prepare is not None  # (the case's steps not begun)
        if fresh and self.protocol != "none":
            result = self._prepare()
            self.end_step += sim.step
            if bar is not None:
                bar.reset(total=self.end_step)
                bar.update(sim.step)
            shown = {k: result[k] for k in ("solid_fraction", "reduced_pressure", "error", "coordination", "stopped")
                     if k in result}  # fmt: skip
            say(f"prepare: {self.protocol} ended at step {sim.step}: "
                + ", ".join(f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items()))
        if fresh:  # the initial state, its contacts and wall loads computed (run(0) changes nothing else)
            sim.run(0)
            say(self._thermo())
            self._frame()
            if self.dumps:
                self._dump(self.dumps)
        events = (self.thermo_every, self.frame_every, self.checkpoint_every, *(d["every"] for d in self.dumps))
        while sim.step < self.end_step:
            nxt = min([self.end_step] + [(sim.step // e + 1) * e for e in events])
            try:
                sim.run(nxt - sim.step)
            except HealthError:
                # the failing state as a last frame, for inspection; no checkpoint of it (the
                # last good one stays the latest, for --resume after a fix)
                if bar is not None:
                    bar.close()
                self._frame()
                raise
            if bar is not None:
                bar.update(nxt - bar.n)
            last = sim.step == self.end_step
            if sim.step % self.thermo_every == 0 or last:
                say(self._thermo())
            if sim.step % self.frame_every == 0 or last:
                self._frame()
            due = [d for d in self.dumps if sim.step % d["every"] == 0]
            if due:
                self._dump(due)
            if sim.step % self.checkpoint_every == 0 or last:
                self._checkpoint()
        if bar is not None:
            bar.close()
        if self.analysis["what"]:
            a = self.analysis
            plane = {} if a["flow_point"] is None else {"flow_plane": {"point_m": a["flow_point"],
                                                                       "normal": a["flow_normal"]}}  # fmt: skip
            target = analyze_simulation(sim, self.out_dir, tuple(a["what"]), plane)
            say(f"analysis: {target}")
