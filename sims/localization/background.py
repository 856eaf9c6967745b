"""The geometric refinement in a child process, so that it runs while the robot acts.

Inline, the dense alignment of step k's frame pair sits between the VOT and the policy: the policy
waits for it. `BackgroundRefiner` hands the pair to a child process instead (`submit`) and returns
at once; the robot plans, moves and renders the next frame on one core while the alignment runs on
the other, and `FusedLocalizer` fuses the result at the next update (`result`), with the stamps of
the step it belongs to. The estimator takes it as a late measurement: it rewinds to the node
before that step and replays, so the EKF's estimate after it is what in-order arrival gives. What
changes is the estimate the policy acts on in between: the most recent step is known from the
wheels and the IMU alone for that one step.

The child is a plain ``python -m sims.localization.background`` subprocess (not a
multiprocessing child, which a pool worker, itself daemonic, may not start), speaking pickled
messages over its stdin and a private copy of its stdout. It runs the same `StepRefiner` on the
same frames, so each alignment's result is bit for bit what the inline refiner gives for that
pair. It exits when its parent closes the pipe or dies.
"""

from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
import weakref
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from sims.localization.refined import (RefinedStep, RefineFloors, StepRefiner, check_cov_scale, refiner_params,
                                      refines_pair)
from sims.world.types import CameraIntrinsics, Observation, StepResult

__all__ = ["BackgroundRefiner", "cached_background_refiner"]

_PROJECT_ROOT = Path(__file__).resolve().parents[2]


class BackgroundRefiner:
    """A `StepRefiner` in a child process: at most one alignment in flight.

    `submit` sends a step's frame pair and start and returns at once; `result` waits for that
    alignment and returns its `RefinedStep`. Arguments as `StepRefiner`'s. The child starts at
    the first `submit` (about a second: it imports OpenCV and loads the compiled kernels) and
    lives until `close` (or the end of this process). Frame t of a pair is not sent again when it
    is the very array sent as frame t+1 of the pair before (the child keeps that one)."""

    background = True

    def __init__(self, camera: CameraIntrinsics, params: Any | None = None,
                 floors: RefineFloors | bool = RefineFloors.NONE, rgb_only: bool = False,
                 cov_scale: float | None = None) -> None:
        if not isinstance(rgb_only, bool):
            raise TypeError(f"rgb_only must be a bool, got {rgb_only!r}")
        self.floors = RefineFloors.of(floors)
        self.rgb_only = rgb_only
        if params is not None or cov_scale is not None:
            params = refiner_params(params, self.floors, cov_scale)
        # None: the child builds the default `loop_params` itself.
        self._init = (camera, params, self.floors, rgb_only)
        self._proc: subprocess.Popen | None = None
        self._out: BinaryIO | None = None
        self._in_flight = False
        self._last_sent: tuple[Any, Any] | None = None
        self.attempts = 0
        self.accepted = 0
        self._finalizer = weakref.finalize(self, _stop, [None])

    def applies(self, modalities: tuple[str, ...]) -> bool:
        """As `StepRefiner.applies`."""
        return refines_pair(modalities, self.rgb_only)

    @property
    def in_flight(self) -> bool:
        """Whether an alignment was submitted and its result not yet taken."""
        return self._in_flight

    def submit(self, step: StepResult, prev_obs: Observation, modalities: tuple[str, ...],
               vo_mean: np.ndarray, vo_cov: np.ndarray, gyro_yaw: float | None,
               travel: tuple[float, float] | None = None) -> None:
        """Start aligning frame t (`prev_obs`) to frame t+1 (`step.obs`); arguments as
        `StepRefiner.refine`'s. RuntimeError while an earlier result has not been taken."""
        if self._in_flight:
            raise RuntimeError("submit: the previous alignment's result has not been taken (call result() first)")
        frames = [tuple(getattr(o, m) if m in modalities else None for m in ("rgb", "depth"))
                  for o in (prev_obs, step.obs)]
        last = self._last_sent
        alive = self._proc is not None and self._proc.poll() is None
        same_t = alive and last is not None and all(a is b for a, b in zip(frames[0], last))
        msg = ("refine", None if same_t else frames[0], frames[1], tuple(modalities),
               np.asarray(vo_mean, float), np.asarray(vo_cov, float), None if gyro_yaw is None else float(gyro_yaw),
               None if travel is None else (float(travel[0]), float(travel[1])))
        self._send(msg)
        self._last_sent = frames[1]
        self._in_flight = True
        self.attempts += 1

    def result(self) -> RefinedStep:
        """The submitted alignment's result (waits for it). RuntimeError when nothing is in
        flight, or when the child failed (its error is in the message)."""
        if not self._in_flight:
            raise RuntimeError("result: no alignment in flight (submit one first)")
        self._in_flight = False
        reply = self._receive()
        if reply[0] != "ok":
            self._last_sent = None
            raise RuntimeError(f"the background refinement failed:\n{reply[1]}")
        r: RefinedStep = reply[1]
        self.accepted += int(r.ok)
        return r

    def discard(self) -> None:
        """Drop the result in flight, if any (an episode that ended before it was taken)."""
        if self._in_flight:
            self._in_flight = False
            self._receive()

    def close(self) -> None:
        """Stop the child (a later `submit` starts a new one)."""
        self._in_flight = False
        self._last_sent = None
        proc, self._proc = self._proc, None
        self._out = None
        _stop([proc])

    def _start(self) -> None:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([os.fspath(_PROJECT_ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
        self._proc = subprocess.Popen([sys.executable, "-m", "sims.localization.background"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        self._out = self._proc.stdout
        self._finalizer.detach()
        self._finalizer = weakref.finalize(self, _stop, [self._proc])
        self._send(("init",) + self._init)
        if self._receive()[0] != "ok":
            raise RuntimeError("the background refinement did not start")

    def _send(self, msg: tuple) -> None:
        if self._proc is None or self._proc.poll() is not None:
            self._start()
        try:
            pickle.dump(msg, self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:
            raise RuntimeError(f"the background refinement's child is gone (exit code {self._proc.poll()})") from exc

    def _receive(self) -> tuple:
        try:
            return pickle.load(self._out)
        except EOFError as exc:
            code = self._proc.wait() if self._proc is not None else None
            self._proc = None
            raise RuntimeError(f"the background refinement's child exited (code {code}); see its stderr") from exc


def _stop(holder: list) -> None:
    proc = holder[0]
    if proc is None or proc.poll() is not None:
        return
    try:
        proc.stdin.close()
        proc.wait(timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        proc.kill()
        proc.wait()


_CACHE: dict[tuple, BackgroundRefiner] = {}


def cached_background_refiner(camera: CameraIntrinsics, floors: RefineFloors | bool = RefineFloors.NONE,
                              rgb_only: bool = False, cov_scale: float | None = None) -> BackgroundRefiner:
    """One `BackgroundRefiner` (and child process) per setting in this process, reused by every
    episode it runs (like `sims.localization.cached_front_end`); stopped at exit. `cov_scale`:
    the loop's variance factor on the pair-level calibration (`loop_params`; None: its default)."""
    cov_scale = check_cov_scale(cov_scale)
    key = (camera, RefineFloors.of(floors), rgb_only, cov_scale)
    ref = _CACHE.get(key)
    if ref is None:
        ref = _CACHE[key] = BackgroundRefiner(camera, floors=floors, rgb_only=rgb_only, cov_scale=cov_scale)
    ref.discard()
    return ref


@atexit.register
def _close_all() -> None:
    for ref in _CACHE.values():
        ref.close()


def _serve(inp: BinaryIO, out: BinaryIO) -> None:
    """The child's loop: ("init", camera, params, floors, rgb_only) builds the refiner;
    ("refine", frame_t or None, frame_t1, modalities, mean, cov, gyro_yaw, travel) aligns a pair (frame t
    None: the frame t+1 of the pair before). Each gets ("ok", ...) or ("error", traceback)."""
    import traceback

    from vo_model.refine import RGBDFrame

    refiner: StepRefiner | None = None
    last: tuple[Any, Any] | None = None
    while True:
        try:
            msg = pickle.load(inp)
        except EOFError:
            return
        try:
            if msg[0] == "init":
                refiner = StepRefiner(*msg[1:])
                reply: tuple = ("ok",)
            else:
                _, f0, f1, mods, mean, cov, gyro, travel = msg
                f0 = last if f0 is None else f0
                last = f1
                frames = [RGBDFrame(rgb=f[0], depth=f[1]) for f in (f0, f1)]
                reply = ("ok", refiner.refine_frames(frames[0], frames[1], mods, mean, cov, gyro, travel))
        except Exception:  # the parent raises it, with this traceback
            last = None
            reply = ("error", traceback.format_exc())
        pickle.dump(reply, out, protocol=pickle.HIGHEST_PROTOCOL)
        out.flush()


def main() -> None:
    # The protocol owns the original stdout; anything a library prints goes to stderr.
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    _serve(sys.stdin.buffer, out)


if __name__ == "__main__":
    main()
