"""Probe-stage benchmarks: per-frame update speed and offline unwrap speed/accuracy.

    .venv/bin/python benchmarks/bench_unwrap.py [--frames N] [--skip-skylibs]

Times are CPU time of the (single) working thread (time.thread_time), so that a busy shared
machine does not inflate them; cv2 runs with one thread and the process is pinned to one CPU.

1. Per-frame probe update at 640x480 on one core:
   extraction (pose -> ball, edge refinement, sharpness), maps, remap to a 256x128 equirect,
   fill, clipped-energy recovery, 64x64 cube faces; median time per stage over N frames of a
   synthetic orbit: the probe's share of the issue's < 3 ms lighting update (bench_lighting.py
   times the whole update).
2. Offline unwrap of a 512x512 orthographic mirror-ball photo to a 1024x512 equirect: ours
   (probelit.probe.formats.convert: one compiled bilinear remap on cached per-texel blocks,
   then the blind spot's fill) against skylibs' ``EnvironmentMap(img, 'sphere').convertTo('latlong', 512)``,
   both compared with the analytic environment the synthetic ball was rendered from (skylibs'
   latlong axes aligned to ours first). Timed: one call each, from the float32 photo in memory
   to the filled float32 map, maps cached (ours; the first call is shown too); the best of
   several runs. Two ways, both printed: (a) one core, CPU time of the process, cv2 with one
   thread and numba's parallel kernels on one thread; (b) wall time with every CPU
   of the machine allowed: our remap kernel splits the texels over numba's threads (one per
   CPU), the fill uses cv2's, and skylibs runs as it does (NumPy/SciPy, single-threaded here):
   what a user waits for. Both are timed the same way within (a) and within (b), interleaved
   (rounds of 4 calls of ours and 1 of skylibs, ten in (a), five in (b); the best of each). The issue's
   target (at least 30x faster at equal accuracy) is printed for both; (b) depends on how busy
   the other CPUs are. The kernels are compiled (or loaded from numba's cache) before the
   process is pinned to one core, so that numba's worker threads may run on every CPU.
3. Clipped-energy recovery: upper-hemisphere irradiance error against the unclipped truth with
   and without the paper-based recovery, on synthetic frames with clipped lamps.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from probelit.core.color import decode_8bit
from probelit.core.envmap import equirect_directions
from probelit.probe import capture as cap


def clock() -> float:
    """CPU time of this thread, seconds: on a shared machine, wall time would count the time
    other processes hold the core (cv2 runs single-threaded here, so all work is this thread's)."""
    return time.thread_time()


def clock_all() -> float:
    """CPU time of the whole process (any helper threads a library starts count too)."""
    return time.process_time()


_CPUS_AT_START: set[int] = set()


def _all_cpus() -> set[int]:
    """The CPUs this process was allowed at start (all of them, unless the caller restricted it)."""
    return _CPUS_AT_START or set(range(os.cpu_count() or 1))


def pin_one_core() -> None:
    """One core, one thread: cv2 with one thread, numba's pool held to one thread (its OpenMP
    workers, pinned beside the main thread, would spin-wait on the same core and count in the
    process's CPU time: one-core readings of the offline unwrap ranged 1.5-7 ms), the process on
    its first CPU."""
    cv2.setNumThreads(1)
    _set_numba_threads(1)
    try:
        _CPUS_AT_START.update(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {sorted(_CPUS_AT_START)[0]})
    except (AttributeError, OSError):
        pass


def _set_numba_threads(n: int | None) -> None:
    """numba's parallel kernels on ``n`` threads (None: all it started with)."""
    import numba

    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS if n is None else n)


class _all_cores:
    """Within the block: every CPU of :func:`_all_cpus` allowed and cv2 with one worker thread
    per CPU; pinned to one core with one thread again afterwards."""

    def __enter__(self):
        try:
            os.sched_setaffinity(0, _all_cpus())
        except (AttributeError, OSError):
            pass
        cv2.setNumThreads(len(_all_cpus()))
        _set_numba_threads(None)
        return self

    def __exit__(self, *exc):
        pin_one_core()
        return False


def warm_up_kernels() -> float:
    """Compile (or load from numba's on-disk cache) the compiled kernels before any timing, so
    that no JIT compile lands in a timed call; returns the seconds it took."""
    from probelit.lighting import kernels as lk
    from probelit.probe import kernels as pk

    t = time.perf_counter()
    pk.warm_up()
    lk.warm_up()
    return time.perf_counter() - t


def bench_per_frame(n_frames: int) -> None:
    from probelit.synth import clipped_lamp_views, default_camera, default_rig

    cam, rig = default_camera(), default_rig()
    frames = [(decode_8bit(fr.image_bgr), fr.truth.pose) for fr in clipped_lamp_views(3, camera=cam, rig=rig)]
    warm_up_kernels()
    for lin, pose in frames:  # warm caches (tables, grids)
        cap.capture_environment(lin, cam, rig, pose)
    for label, static in (("moving camera (new pose every frame)", False), ("static camera (maps reused)", True)):
        stages: dict[str, list] = {}
        for i in range(n_frames):
            lin, pose = frames[0 if static else i % len(frames)]
            t = {}
            t0 = clock()
            cap.capture_environment(lin, cam, rig, pose, timings=t)
            t["capture_environment"] = clock() - t0
            for k, v in t.items():
                stages.setdefault(k, []).append(1e3 * v)
        print(f"per-frame probe update, {label}: 640x480 frame, 256x128 equirect + 6x64x64 cube, "
              f"one core, median of {n_frames}:")
        for k, v in stages.items():
            print(f"  {k:20s} {np.median(v):7.3f} ms   (p10 {np.percentile(v, 10):.3f}, p90 {np.percentile(v, 90):.3f})")
        print("  (the probe's share of one lighting update; the issue's < 3 ms is for the whole update, "
              "probe + SH + lights + filter: bench_lighting.py prints it)")


def _analytic_env(d: np.ndarray) -> np.ndarray:
    """A smooth, asymmetric analytic environment (..., 3) of directions in M, with a sharp-ish
    bright spot, so both orientation and resolution errors show."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    base = np.stack([0.5 + 0.3 * x + 0.1 * z, 0.4 + 0.25 * y + 0.2 * z * z, 0.3 + 0.2 * z + 0.1 * x * y], -1)
    spot = np.exp((d @ np.array([0.48, 0.6, 0.64]) - 1.0) / 0.002)[..., None] * np.array([2.0, 1.8, 1.5])
    stripes = 0.1 * np.sin(12 * np.arctan2(y, x))[..., None] * np.clip(1 - z * z, 0, 1)[..., None]
    return (base + spot + stripes).astype(np.float32)


def _render_ortho_ball(size: int, ss: int = 4) -> np.ndarray:
    """A size x size orthographic mirror-ball photo of the analytic environment (our ball format),
    ray-traced with ss x ss supersampling."""
    from probelit.probe.formats import format_directions

    d, inside = format_directions("ball", size * ss, size * ss)
    img = np.where(inside[..., None], _analytic_env(d), 0.0).astype(np.float32)
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)


def _best_of(fn, repeats: int, timer) -> float:
    """Seconds of the fastest of ``repeats`` calls of ``fn`` measured with ``timer``."""
    ts = []
    for _ in range(repeats):
        t = timer()
        fn()
        ts.append(timer() - t)
    return min(ts)


def bench_vs_skylibs(repeats: int = 5, png_dir: str | None = None) -> None:
    from probelit.probe import formats
    from probelit.probe.formats import B_TO_M, convert

    warm_up_kernels()
    ball = _render_ortho_ball(512)
    dirs = equirect_directions(1024, 512)
    truth = _analytic_env(dirs)
    formats._plan.cache_clear()
    t = clock_all()
    ours = convert(ball, "ball", "equirect", 1024)
    t_cold = clock_all() - t
    ours = convert(ball, "ball", "equirect", 1024)
    try:
        import envmap as skylibs  # skylibs==0.7.7 (benchmark-only dependency)
    except ImportError:
        t_ours = _best_of(lambda: convert(ball, "ball", "equirect", 1024), repeats, clock_all)
        print(f"ours, maps cached {1e3 * t_ours:.1f} ms; skylibs not installed (pip install skylibs==0.7.7): "
              "comparison skipped")
        return

    def run_sky():
        return skylibs.EnvironmentMap(ball.copy(), "sphere").convertTo("latlong", 512)

    e = run_sky()
    # (a) Interleaved too: the host's speed swings by up to 2x within seconds here, and a
    # ratio of two bests taken a minute apart swung with it (23-33x from run to run).
    t_ours = t_sky = np.inf
    for _ in range(2 * repeats):
        t_ours = min(t_ours, _best_of(lambda: convert(ball, "ball", "equirect", 1024), 4, clock_all))
        t_sky = min(t_sky, _best_of(run_sky, 1, clock_all))
    # (b) wall time, all CPUs allowed, cv2 with its threads; skylibs as it runs.
    n_cpu = len(_all_cpus())
    with _all_cores():
        n_thr = cv2.getNumThreads()
        # Interleaved, so that both meet the same load on a shared machine; best of each.
        t_ours_wall = t_sky_wall = np.inf
        for _ in range(repeats):
            t_ours_wall = min(t_ours_wall, _best_of(lambda: convert(ball, "ball", "equirect", 1024), 4, time.perf_counter))
            t_sky_wall = min(t_sky_wall, _best_of(run_sky, 1, time.perf_counter))
        ours_mt = convert(ball, "ball", "equirect", 1024)
    sky = np.asarray(e.data, np.float32)[..., :3]
    # Align skylibs' axes: its sphere format shows world -z at the ball's centre (x right, y up),
    # so its world (x, y, z) is our probe-image frame B as (x, y, -z); B enters M by B_TO_M.
    sh, sw = sky.shape[:2]
    ex, ey, ez, _ = skylibs.EnvironmentMap(np.zeros((sh, sw, 3)), "latlong").worldCoordinates()
    d_sky = np.stack([ex, ey, -ez], -1) @ B_TO_M.T
    truth_sky = _analytic_env(d_sky)
    # Accuracy where both are meaningful: within 150 degrees of the ball's centre direction.
    cam_dir = B_TO_M @ np.array([0.0, 0.0, 1.0])
    sel_ours = dirs @ cam_dir > np.cos(np.radians(150))
    sel_sky = d_sky @ cam_dir > np.cos(np.radians(150))
    err_ours = np.abs(ours - truth)[sel_ours].mean()
    err_mt = np.abs(ours_mt - truth)[sel_ours].mean()
    err_sky = np.abs(sky - truth_sky)[sel_sky].mean()
    print("offline unwrap, 512x512 orthographic ball photo -> 1024x512 equirect (one call, photo in memory "
          "-> filled map; best of several runs):")
    print(" (a) one core, process CPU time, cv2 with 1 thread:")
    print(f"  ours, first call (maps computed) {1e3 * t_cold:8.1f} ms")
    print(f"  ours, maps cached                {1e3 * t_ours:8.1f} ms   mean abs error vs analytic {err_ours:.5f}")
    print(f"  skylibs                          {1e3 * t_sky:8.1f} ms   mean abs error vs analytic {err_sky:.5f}"
          "   (its axes aligned to ours)")
    print(f"  speed ratio {t_sky / t_ours:.1f}x cached, {t_sky / t_cold:.1f}x first call; "
          f"error ours/skylibs {err_ours / err_sky:.2f} (target >= 30x at equal accuracy, one core: "
          f"{'met' if t_sky / t_ours >= 30 else 'NOT met'})")
    print(f" (b) wall time, {n_cpu} CPUs allowed: ours with cv2's {n_thr} threads, skylibs as it runs "
          "(NumPy/SciPy, single-threaded):")
    print(f"  ours, maps cached                {1e3 * t_ours_wall:8.1f} ms   mean abs error vs analytic {err_mt:.5f}")
    print(f"  skylibs                          {1e3 * t_sky_wall:8.1f} ms")
    ratio = t_sky_wall / t_ours_wall
    print(f"  speed ratio {ratio:.1f}x (target >= 30x at equal accuracy: {'met' if ratio >= 30 else 'NOT met'}; "
          f"error ours/skylibs {err_mt / err_sky:.2f})")
    if png_dir:
        from probelit.core.color import encode_8bit

        os.makedirs(png_dir, exist_ok=True)
        cv2.imwrite(os.path.join(png_dir, "bench_ours.png"), encode_8bit(np.clip(ours, 0, 1)))
        cv2.imwrite(os.path.join(png_dir, "bench_skylibs.png"), encode_8bit(np.clip(np.nan_to_num(sky), 0, 1)))
        cv2.imwrite(os.path.join(png_dir, "bench_truth.png"), encode_8bit(np.clip(truth, 0, 1)))


def bench_energy(n: int = 4) -> None:
    from probelit.synth import Lamp, add_lamps, auto_exposure, default_camera, default_rig, irradiance, \
        orbit_pose, procedural_room_env, render_frame

    cam, rig = default_camera(), default_rig()
    normals = np.array([[0, 0, 1], [0.5, 0, 0.866], [-0.5, 0, 0.866], [0, 0.5, 0.866], [0, -0.5, 0.866],
                        [0.7, 0.7, 0.2], [-0.6, 0.3, 0.74]])
    before, after = [], []
    for i in range(n):
        env = add_lamps(procedural_room_env(256, 128, seed=10 + i),
                        [Lamp([0.3 - 0.2 * i, 0.2, 0.93], [3.0, 2.8, 2.5], 0.05), Lamp([-0.6, 0.5, 0.6], [1.0, 1.0, 1.1], 0.04)])
        exp = auto_exposure(env)
        pose = orbit_pose(0.45, 40 + 6 * i, -70 + 35 * i, (0, 0.05, 0))
        fr = render_frame(cam, rig, pose, env, exposure=exp, seed=i, supersample=1)
        lin = decode_8bit(fr.image_bgr)
        e0 = cap.capture_environment(lin, cam, rig, pose, recover_clipped=False)
        e1 = cap.capture_environment(lin, cam, rig, pose)
        for nrm in normals:
            t = irradiance(env, nrm) * exp
            before.append(np.abs(irradiance(e0.equirect, nrm) - t).mean() / t.mean())
            after.append(np.abs(irradiance(e1.equirect, nrm) - t).mean() / t.mean())
    print(f"clipped-energy recovery, {n} synthetic frames with clipped lamps, {len(normals)} upward normals:")
    print(f"  relative irradiance error without recovery {np.mean(before):.3f}, with {np.mean(after):.3f} "
          f"(ratio {np.mean(after) / np.mean(before):.3f}; target <= 0.5)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--skip-skylibs", action="store_true")
    ap.add_argument("--png", default=None, help="folder to write the unwraps to, to look at")
    args = ap.parse_args()
    # Compile the kernels before pinning: numba's worker threads keep the CPUs they start with,
    # and (b) below lets the threaded offline remap use every CPU.
    warm_up_kernels()
    pin_one_core()
    try:
        print("load average (1, 5, 15 min): %.2f %.2f %.2f on %d CPUs" % (*os.getloadavg(), os.cpu_count() or 0))
    except OSError:
        pass
    bench_per_frame(args.frames)
    if not args.skip_skylibs:
        bench_vs_skylibs(png_dir=args.png)
    bench_energy()


if __name__ == "__main__":
    main()
