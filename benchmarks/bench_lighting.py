"""Lighting accuracy and speed on synthetic captures from real HDRIs with added lamps.

    .venv/bin/python benchmarks/bench_lighting.py [--quick] [--draws N] [--all-maps] [--rig-error-mm E] [--orbits]

Scenes: HDRIs of ../shared/data/hdri (low-passed to 128 x 64, at 512 x 256), each with one lamp added (synth.add_lamps,
3 degrees radius, irradiance 3 x the map's own floor irradiance, or more when the map's own
sun is brighter, so that the lamp is the strongest light), seen by synth.default_camera at
640 x 480 (ball radius about 29 px) and 1280 x 720 (about 55 px) from a random pose, with the
true pose given. The frames are ray-cast with 4 x 4 rays per pixel (SUPERSAMPLE; see main for why).

Figures, per resolution and input:
- ``hdr``: the frame's linear radiance with sensor noise (what a bracket merge gives);
  ``8bit``: the camera's sRGB 8-bit frame at auto exposure (the lamp clips; the probe stage
  recovers clipped energy from the paper's irradiance).
- light error: angle (deg) between the strongest estimated light and the lamp.
- SH irradiance relative RMSE: E(n) from the estimated map's SH9 vs from the true map's SH9
  (the true map x exposure, 256 x 128), over the upward normals of a 64 x 16 grid (n_z > 0),
  solid-angle weighted: sqrt(sum w |E_est - E_true|^2 / sum w |E_true|^2); "blind from truth":
  the texels the ball cannot show (confidence 0) taken from the truth, i.e. against the truth
  the frame can see; "filled": as the probe filled them.
- time of one lighting update at 640 x 480 (pose given; OMP_NUM_THREADS=1, cv2 1 thread),
  median over frames: probe unwrap (capture_environment: extraction, 64^3 cube, 256 x 128 map)
  and this stage (SH, lights, ambient, temporal filter). Timed as CPU time of the working
  thread (time.thread_time; all the work runs on it), so that other processes on a shared
  machine do not inflate it.
Targets: light error < 3 deg at 640 x 480, < 2 deg at 1280 x 720; SH RMSE < 5 %; update < 3 ms
(this stage's share well under 1.5 ms).
"""

from __future__ import annotations

import os

os.environ["OMP_NUM_THREADS"] = "1"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from probelit.core.color import decode_8bit, luminance  # noqa: E402
from probelit.core.envmap import equirect_directions, equirect_solid_angles, read_env, resize_equirect  # noqa: E402
from probelit.core.sh import sh_irradiance  # noqa: E402
from probelit.lighting.estimate import lighting_from_env  # noqa: E402
from probelit.lighting.sh import irradiance_sh  # noqa: E402
from probelit.lighting.temporal import LightingFilter  # noqa: E402
from probelit.probe.capture import capture_environment  # noqa: E402
from probelit.synth import (Lamp, add_lamps, auto_exposure, default_camera, default_rig,  # noqa: E402
                            floor_irradiance, random_pose, render_frame)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "hdri"
SUPERSAMPLE = 4  # rays per pixel along each axis in the synthetic frames (see main)
UP_N = equirect_directions(64, 32)[:16]
UP_W = equirect_solid_angles(64, 32)[:16]


def angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


def sh_rmse(est_map: np.ndarray, true_map: np.ndarray) -> float:
    """Relative RMSE of SH9 irradiance over upward normals (solid-angle weighted)."""
    return sh_coefficients_rmse(irradiance_sh(est_map), irradiance_sh(true_map))


def sh_coefficients_rmse(est_sh: np.ndarray, true_sh: np.ndarray) -> float:
    """:func:`sh_rmse` of two SH9 (9, 3) of radiance."""
    Ee = sh_irradiance(np.asarray(est_sh), UP_N)
    Et = sh_irradiance(np.asarray(true_sh), UP_N)
    w = UP_W[..., None]
    return float(np.sqrt(np.sum(w * (Ee - Et) ** 2) / np.sum(w * Et ** 2)))


def make_scene(path: Path, rng: np.random.Generator):
    # Low-pass the map to 128 x 64 (2.8 degree texels) and back to 512 x 256: the renderer
    # point-samples the ball with SUPERSAMPLE^2 rays per pixel (one pixel sees about 6 degrees),
    # so a 0.5 degree sun would be hit or missed at random, which no estimator can undo.
    env0 = cv2.resize(resize_equirect(read_env(path), 128, 64), (512, 256), interpolation=cv2.INTER_LINEAR)
    el, az = np.radians(rng.uniform(25, 70)), rng.uniform(-np.pi, np.pi)
    d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    irr = 3.0 * floor_irradiance(env0)
    own = lighting_from_env(resize_equirect(env0, 256, 128)).lights
    if own:  # keep the lamp the strongest light even next to the map's own sun
        own_lum = float(luminance(own[0].color.astype(np.float32)))
        irr *= max(1.0, 2.0 * own_lum / float(luminance(irr.astype(np.float32))))
    return add_lamps(env0, [Lamp(d, irr, np.radians(3.0))]), d


def evaluate(frames, quick: bool, rig_error_mm: float = 0.0) -> None:
    print(f"\n{'map':28s} {'res':>9s} {'input':>5s} {'r_px':>5s} {'light err':>9s} "
          f"{'SH rmse (blind from truth)':>26s} {'SH rmse (filled)':>16s}")
    if rig_error_mm > 0:
        print(f"(the rig given to the probe has the ball {rig_error_mm:g} mm off per axis, at random: "
              f"a hand-measured rig)")
    rows = []
    err_rng = np.random.default_rng(11)
    for name, res, fr, lamp, true_map in frames:
        cam = fr.truth.camera
        rig = fr.truth.rig
        if rig_error_mm > 0:
            moved = np.asarray(rig.probe.center_m) + err_rng.normal(0.0, rig_error_mm * 1e-3, 3)
            rig = dataclasses.replace(rig, probe=dataclasses.replace(rig.probe, center_m=moved))
        for kind in ("hdr", "8bit"):
            if kind == "hdr":
                rng = np.random.default_rng(1)
                img = fr.linear_rgb + rng.normal(0, 0.002, fr.linear_rgb.shape).astype(np.float32)
            else:
                img = decode_8bit(fr.image_bgr)
            try:
                env = capture_environment(img, cam, rig, fr.truth.pose)
            except Exception as err:  # noqa: BLE001 - report and go on
                print(f"{name:28s} {res:>9s} {kind:>5s}  probe failed: {err}")
                continue
            L = lighting_from_env(env, work_width=128)  # as estimate_lighting does
            err = angle_deg(L.lights[0].direction, lamp) if L.lights else 180.0
            blind = env.confidence <= 0
            rm_t = sh_rmse(np.where(blind[..., None], true_map, env.equirect), true_map)
            rm_f = sh_rmse(env.equirect, true_map)
            rows.append((res, kind, err, rm_t, rm_f))
            print(f"{name:28s} {res:>9s} {kind:>5s} {env.observation.radius_px:5.1f} {err:8.2f}d "
                  f"{100 * rm_t:25.1f}% {100 * rm_f:15.1f}%")
    print("\nsummary (median / max over scenes):")
    for res in sorted({r[0] for r in rows}):
        for kind in ("hdr", "8bit"):
            sel = [r for r in rows if r[0] == res and r[1] == kind]
            if not sel:
                continue
            e = np.array([r[2] for r in sel])
            t = np.array([r[3] for r in sel])
            f = np.array([r[4] for r in sel])
            target = 3.0 if res == "640x480" else 2.0
            print(f"  {res:>9s} {kind:>5s}: light error median {np.median(e):5.2f} deg, max {e.max():6.2f} deg "
                  f"(target < {target:.0f}: {'met' if e.max() < target else 'NOT met'} on every scene, "
                  f"{np.mean(e < target) * 100:.0f} % of scenes); SH rmse median {100 * np.median(t):.1f} %, "
                  f"max {100 * t.max():.1f} % (target < 5 %: {np.mean(t < 0.05) * 100:.0f} % of scenes); "
                  f"filled median {100 * np.median(f):.1f} %; both targets met on {np.sum((e < target) & (t < 0.05))} "
                  f"of {len(sel)}")


def timing(frames640, n_iter: int) -> None:
    """Median time of one update at 640 x 480, pose given, on one core."""
    from probelit.lighting.lights import find_lights

    from probelit.lighting import kernels as lighting_kernels
    from probelit.probe import kernels as probe_kernels

    probe_kernels.warm_up()  # compile (or load from numba's cache) before anything is timed
    lighting_kernels.warm_up()
    filt = LightingFilter()
    t_probe, t_stage, t_filter, t_sh, t_find = [], [], [], [], []
    parts: list[dict] = []  # capture_environment's own split of the probe time, per frame
    inputs = [(decode_8bit(fr.image_bgr), fr.truth) for fr in frames640]
    clock = time.thread_time  # CPU time of this (the only working) thread: see the module notes
    for i in range(n_iter):
        img, truth = inputs[i % len(inputs)]
        t0 = clock()
        split: dict = {}
        env = capture_environment(img, truth.camera, truth.rig, truth.pose, timings=split)
        t1 = clock()
        parts.append(split)
        L = lighting_from_env(env, work_width=128)  # as estimate_lighting does
        t2 = clock()
        filt.update(L)
        t3 = clock()
        small = resize_equirect(env.equirect, 128, 64)
        irradiance_sh(small)
        t4 = clock()
        find_lights(small)
        t5 = clock()
        t_probe.append(t1 - t0)
        t_stage.append(t2 - t1)
        t_filter.append(t3 - t2)
        t_sh.append(t4 - t3)
        t_find.append(t5 - t4)
    ms = lambda v: 1e3 * float(np.median(v))  # noqa: E731
    total = ms(t_probe) + ms(t_stage) + ms(t_filter)
    # The same per round of 40 frames: this shared machine's host slows every stage by 10-30 %
    # for minutes at a time; the spread of the rounds shows how much of a figure is that.
    per_frame = np.array(t_probe) + np.array(t_stage) + np.array(t_filter)
    rounds = [1e3 * float(np.median(per_frame[i:i + 40])) for i in range(0, len(per_frame) - 39, 40)]
    print(f"\none lighting update at 640x480, pose given, 1 thread, CPU time, median over {n_iter} frames:")
    print(f"  probe unwrap (capture_environment)         {ms(t_probe):6.2f} ms")
    print("    " + ", ".join(f"{k} {ms([p[k] for p in parts]):.2f}" for k in parts[0]) + " (medians, ms)")
    print(f"  lighting_from_env (SH, lights, ambient)    {ms(t_stage):6.2f} ms"
          f"   (SH projection {ms(t_sh):.2f} ms, median cut + merge {ms(t_find):.2f} ms)")
    print(f"  LightingFilter.update                      {ms(t_filter):6.2f} ms")
    print(f"  total                                      {total:6.2f} ms   (target < 3 ms: "
          f"{'met' if total < 3 else 'NOT met'}); this stage {ms(t_stage) + ms(t_filter):.2f} ms "
          f"(aim well under 1.5 ms)")
    if rounds:
        print(f"  per round of 40 frames: {', '.join(f'{r:.2f}' for r in rounds)} ms")
    # The median over frames hides the scenes whose clipped regions split or are many (more
    # shadows to look up): each scene's own median, the slowest named.
    per_scene = [1e3 * float(np.median(per_frame[k::len(inputs)])) for k in range(len(inputs))]
    slow = int(np.argmax(per_scene))
    print(f"  per scene: median {np.median(per_scene):.2f} ms, slowest {per_scene[slow]:.2f} ms "
          f"(scene {slow + 1} of {len(inputs)}), {sum(t >= 3 for t in per_scene)} over 3 ms")


def irradiance_errors(paths) -> None:
    """Mean relative irradiance error over normals (64 x 32 grid, solid-angle weighted) against
    the brute-force cosine convolution, per real map: SH9, the seed's blurred cube map, and
    ambient SH + median-cut lights as a renderer adds them."""
    from probelit.lighting.irradiance import exact_irradiance, irradiance_relative_error, seed_diffuse_irradiance

    n, w = equirect_directions(64, 32), equirect_solid_angles(64, 32)
    print("\nirradiance error vs exact (mean relative over normals), per map:")
    rows = []
    for p in paths:
        env = read_env(p)
        E = exact_irradiance(env, n)
        L = lighting_from_env(resize_equirect(env, 256, 128))
        e_sh = irradiance_relative_error(sh_irradiance(irradiance_sh(env), n), E, w)[0]
        e_seed = irradiance_relative_error(seed_diffuse_irradiance(env, n), E, w)[0]
        direct = sh_irradiance(L.sh_ambient, n)
        for li in L.lights:
            cos = np.maximum(n @ li.direction.astype(np.float32), 0)[..., None]
            direct = direct + cos * li.color.astype(np.float32)
        e_al = irradiance_relative_error(direct, E, w)[0]
        rows.append((e_sh, e_seed, e_al))
        print(f"  {p.name:30s} SH9 {100 * e_sh:5.1f} %   seed blur {100 * e_seed:6.1f} %   "
              f"ambient SH + lights {100 * e_al:5.1f} %")
    r = np.array(rows)
    print(f"  median over {len(r)} maps: SH9 {100 * np.median(r[:, 0]):.1f} %, seed {100 * np.median(r[:, 1]):.1f} %, "
          f"ambient SH + lights {100 * np.median(r[:, 2]):.1f} %")


def orbit_memory(paths, views: int = 12, seed: int = 8, jpeg: int = 0, short: tuple[int, float] | None = None,
                 known_exposure: bool = False, sweep: float | None = None) -> None:
    """8-bit frames of a camera going round the rig (``views`` views 360/views deg apart in
    azimuth, elevation 45 +- 10 deg), one scene per map: each view's update alone, and with a
    ShadowMemory carried along the orbit (a lamp's share measured from its shadow in one view
    is used in the views where that shadow hides behind the ball's image). ``jpeg``: the frames
    through JPEG at that quality first (0: off). ``short`` (every, factor): every ``every``-th
    view, from the first, is taken at 1/``factor`` of the exposure, and a third column carries
    an ExposureMemory along too (with the shadow memory): the figures then count the other views
    (``known_exposure``: the memory is told each view's exposure instead of measuring it).
    ``sweep`` LO: instead, an auto exposure that follows the view, LO times the exposure at the
    first view, rising smoothly to the full exposure half-way round and back; every view counted."""
    from probelit.core.errors import ProbelitError
    from probelit.probe.exposure_memory import ExposureMemory
    from probelit.probe.shadow_memory import ShadowMemory
    from probelit.synth import orbit_pose

    rig = default_rig()
    rng = np.random.default_rng(seed)
    cam = default_camera(640, 480)
    keys = ("alone", "memory") + (("exposures",) if short or sweep else ())
    print(f"\n8-bit 640x480 orbits of {views} views, each view alone | with the shadow memory of the views before"
          + (f" | with the exposure memory too; every {short[0]}th view from the first at 1/{short[1]:g} of the "
             f"exposure ({'told' if known_exposure else 'measured'}; '*'), not counted" if short else "")
          + (f" | with the exposure memory too; the exposure {sweep:g}x at the first view, full half-way round"
             if sweep else "") + ":")
    print(f"{'map':28s} SH rmse per view ({'/'.join(keys)}, %)")
    rows: dict[str, list] = {k: [] for k in keys}
    t0 = time.time()
    for p in paths:
        env, lamp = make_scene(p, rng)
        exposure = auto_exposure(env, rig.paper_albedo)
        memories = {"alone": {}, "memory": {"shadow_memory": ShadowMemory()},
                    "exposures": {"shadow_memory": ShadowMemory(), "exposure_memory": ExposureMemory()}}
        cells = []
        for i in range(views):
            pose = orbit_pose(0.45, 45 + 10 * np.sin(2 * np.pi * i / views), -180 + 360 * i / views)
            dark = short is not None and i % short[0] == 0
            ex = exposure / short[1] if dark else exposure
            if sweep:
                ex = exposure * (sweep + (1.0 - sweep) * 0.5 * (1.0 - np.cos(2 * np.pi * i / views)))
            true_map = resize_equirect(env, 256, 128) * np.float32(ex)
            fr = render_frame(cam, rig, pose, env, exposure=ex, noise_std=0.002, supersample=SUPERSAMPLE,
                              ball_shadow=True, blur_px=0.5, seed=int(rng.integers(1 << 30)),
                              jpeg_quality=jpeg or None)
            img = decode_8bit(fr.image_bgr)
            cell = []
            for key in keys:
                kw = dict(memories[key])
                if "exposure_memory" in kw and known_exposure:
                    kw["exposure"] = ex / (exposure / short[1] if short else exposure * sweep)  # to the first view's
                try:
                    e = capture_environment(img, cam, rig, pose, **kw)
                except ProbelitError:  # the ball out of view: counted as missing both targets
                    if not dark:
                        rows[key].append((180.0, 999.0))
                    cell.append("  - ")
                    continue
                L = lighting_from_env(e, work_width=128)
                err = angle_deg(L.lights[0].direction, lamp) if L.lights else 180.0
                sh = 100 * sh_rmse(np.where((e.confidence <= 0)[..., None], true_map, e.equirect), true_map)
                if not dark:
                    rows[key].append((err, sh))
                cell.append(f"{sh:4.1f}")
            cells.append(("*" if dark else "") + "/".join(cell))
        print(f"{p.name:28s} {' '.join(cells)}", flush=True)
    ok = {}
    for key, r in rows.items():
        a = np.array(r)
        ok[key] = (a[:, 0] < 3) & (a[:, 1] < 5)
        print(f"  {key:6s}: both targets met on {ok[key].sum()} of {len(a)} views; light < 3 deg on "
              f"{np.sum(a[:, 0] < 3)}; SH < 5 % on {np.sum(a[:, 1] < 5)}; SH rmse median {np.median(a[:, 1]):.2f} %, "
              f"mean {np.mean(np.minimum(a[:, 1], 100)):.2f} %, max {a[:, 1].max():.1f} %")
    print(f"  the memory mends {np.sum(ok['memory'] & ~ok['alone'])} views and breaks "
          f"{np.sum(ok['alone'] & ~ok['memory'])} ({time.time() - t0:.0f} s)")
    if short or sweep:
        print(f"  the exposure memory (with the shadow memory) against the shadow memory alone: mends "
              f"{np.sum(ok['exposures'] & ~ok['memory'])} views and breaks {np.sum(ok['memory'] & ~ok['exposures'])}")


VIDEO_EXPOSURES = {
    # every 4th frame at 1/16 (darker frames for the probe, or an auto exposure hunting)
    "short": lambda i: 1 / 16 if i % 4 == 2 else 1.0,
    # an auto exposure closing down to half over 8 frames from frame 6, and staying there
    "settle": lambda i: 1.0 - 0.5 * min(max(i - 5, 0), 8) / 8,
}


def video_exposure(paths, pattern: str, frames: int = 24, seed: int = 9) -> None:
    """8-bit 640x480 videos of a camera moving slowly round the rig (5 deg a frame) while the
    exposure changes (``pattern``, VIDEO_EXPOSURES), through the video pipeline's lighting
    path (estimate_lighting with the shadow and exposure memories, then LightingFilter): the
    filtered lighting's SH error against each frame's truth (at that frame's exposure), with
    the filter told each frame's exposure step (the exposure memory's measure, as ARPipeline
    does) and not told (as before)."""
    from probelit.lighting.estimate import estimate_lighting
    from probelit.probe.exposure_memory import ExposureMemory
    from probelit.probe.shadow_memory import ShadowMemory
    from probelit.synth import orbit_pose

    rig = default_rig()
    cam = default_camera(640, 480)
    rng = np.random.default_rng(seed)
    k_of = VIDEO_EXPOSURES[pattern]
    print(f"\n8-bit 640x480 videos of {frames} frames, exposure pattern '{pattern}' "
          f"({', '.join(f'{k_of(i):.3g}' for i in range(min(frames, 16)))}, ...): SH rmse of the filtered lighting "
          f"per frame against that frame's truth, filter told the exposure step | not told (%):")
    rows = {"told": [], "not told": []}
    t0 = time.time()
    for p in paths:
        env, _ = make_scene(p, rng)
        exposure = auto_exposure(env, rig.paper_albedo)
        small = resize_equirect(env, 256, 128)
        state = {key: (ShadowMemory(), ExposureMemory(), LightingFilter()) for key in rows}
        cells = []
        for i in range(frames):
            pose = orbit_pose(0.45, 45 + 5 * np.sin(2 * np.pi * i / frames), -180 + 5 * i)
            ex = exposure * k_of(i)
            fr = render_frame(cam, rig, pose, env, exposure=ex, noise_std=0.002, supersample=SUPERSAMPLE,
                              ball_shadow=True, blur_px=0.5, seed=int(rng.integers(1 << 30)))
            true_sh = irradiance_sh(small * np.float32(ex))
            cell = []
            for key, (shadows, exposures, filt) in state.items():
                raw = estimate_lighting(fr.image_bgr, cam, rig, pose, shadow_memory=shadows,
                                        exposure_memory=exposures)
                step = (raw.env.meta.get("exposure_memory") or {}).get("exposure_step") if key == "told" else None
                out = filt.update(raw, exposure_step=step)
                err = 100 * sh_coefficients_rmse(out.sh, true_sh)
                rows[key].append(err)
                cell.append(f"{min(err, 999):.1f}")
            cells.append("/".join(cell))
        print(f"{p.name:28s} {' '.join(cells)}", flush=True)
    for key, r in rows.items():
        a = np.array(r)
        print(f"  {key:8s}: SH rmse median {np.median(a):.2f} %, mean {np.mean(a):.2f} %, 90th percentile "
              f"{np.percentile(a, 90):.1f} %, max {a.max():.1f} %; under 5 % on {np.sum(a < 5)} of {len(a)} frames")
    print(f"  ({time.time() - t0:.0f} s)")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 maps, 640x480 only")
    ap.add_argument("--draws", type=int, default=1,
                    help="lamps and poses drawn per map (default 1: the figures in the README); more draws show "
                         "how far the figures hold beyond the one draw")
    ap.add_argument("--all-maps", action="store_true",
                    help="all 20 maps, not only the 10 the figures use (the others are the held-out set)")
    ap.add_argument("--rig-error-mm", type=float, default=0.0,
                    help="give the probe a rig whose ball centre is this far off per axis (random, "
                         "standard deviation, mm), as a hand-measured rig is; the frames keep the true one")
    ap.add_argument("--jpeg", type=int, default=0, metavar="Q",
                    help="send the frames through JPEG at quality Q first, as a webcam's MJPEG stream or a "
                         "video codec does (0: off)")
    ap.add_argument("--clip-code", type=int, default=255, metavar="C",
                    help="a camera whose 8-bit frames clip at code C instead of 255 (a tone curve's knee)")
    ap.add_argument("--orbits", action="store_true",
                    help="instead: 12-view orbits round the rig, one per map, each view alone and with the "
                         "shadow memory of the views before (a video's frames)")
    ap.add_argument("--short-every", type=int, default=0, metavar="N",
                    help="with --orbits: every N-th view at a shorter exposure, and a third column with the "
                         "exposure memory (probe.exposure_memory); 0: off")
    ap.add_argument("--short-exposure", type=float, default=16.0, metavar="F",
                    help="with --short-every: those views at 1/F of the exposure (default 16)")
    ap.add_argument("--exposure-sweep", type=float, default=0.0, metavar="LO",
                    help="with --orbits: an auto exposure following the view, LO x at the first view and full "
                         "half-way round, and a third column with the exposure memory; 0: off")
    ap.add_argument("--known-exposure", action="store_true",
                    help="with --short-every: the memory is told each view's exposure instead of measuring it")
    ap.add_argument("--video-exposure", choices=sorted(VIDEO_EXPOSURES), default=None,
                    help="instead: slow 24-frame videos whose exposure changes (short: every 4th frame at 1/16; "
                         "settle: an auto exposure closing down to half), the filtered lighting with and without "
                         "the exposure steps")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"shared data not found: {DATA}; nothing to measure")
        return 1
    all_paths = sorted(p for p in DATA.rglob("*") if p.suffix in (".hdr", ".exr"))
    if args.video_exposure:
        video_exposure(all_paths[::7] if args.quick else all_paths if args.all_maps else all_paths[::2],
                       args.video_exposure)
        return 0
    if args.orbits:
        orbit_memory(all_paths[::7] if args.quick else all_paths if args.all_maps else all_paths[::2], jpeg=args.jpeg,
                     short=(args.short_every, args.short_exposure) if args.short_every > 0 else None,
                     known_exposure=args.known_exposure, sweep=args.exposure_sweep or None)
        return 0
    irradiance_errors(all_paths[::7] if args.quick else all_paths)
    paths = all_paths[::7] if args.quick else all_paths if args.all_maps else all_paths[::2]
    rig = default_rig()
    rng = np.random.default_rng(7)
    resolutions = [(640, 480)] if args.quick else [(640, 480), (1280, 720)]
    frames, frames640 = [], []
    t0 = time.time()
    for draw, p in ((d, p) for d in range(max(args.draws, 1)) for p in paths):
        env, lamp = make_scene(p, rng)
        exposure = auto_exposure(env, rig.paper_albedo)
        cam640 = default_camera(640, 480)
        pose = random_pose(rng, distance_range=(0.42, 0.48), elevation_deg_range=(30, 60), camera=cam640, rig=rig)
        true_map = resize_equirect(env, 256, 128) * np.float32(exposure)
        for w, h in resolutions:
            cam = default_camera(w, h)
            # 4 x 4 rays per pixel: a sensor integrates the whole pixel. With 2 x 2 point samples a
            # sun or lamp about a pixel wide on a 30 px ball is hit or missed at random: on
            # lebombo at 640 x 480 the SH error then swings from 4.5 to 20 % with the renderer's
            # seed alone (0.8-1.0 % at 4 x 4, 0.6-0.8 % at 6 x 6), which measures the synthetic
            # camera, not the probe.
            fr = render_frame(cam, rig, pose, env, exposure=exposure, noise_std=0.002, supersample=SUPERSAMPLE,
                              ball_shadow=True, blur_px=0.5, seed=int(rng.integers(1 << 30)),
                              jpeg_quality=args.jpeg or None)
            if args.clip_code < 255:
                fr.image_bgr = np.minimum(fr.image_bgr, np.uint8(args.clip_code))
            frames.append((p.name if args.draws <= 1 else f"{p.name} #{draw + 1}", f"{w}x{h}", fr, lamp, true_map))
            if w == 640 and draw == 0:
                frames640.append(fr)
    print(f"rendered {len(frames)} synthetic frames in {time.time() - t0:.0f} s")
    evaluate(frames, args.quick, args.rig_error_mm)
    timing(frames640, 60 if args.quick else 200)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
