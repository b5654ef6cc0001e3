"""Pictures of a replayed fall, drawn by MuJoCo's own renderer offscreen.

* ``scene_model(rp)``: the fall's MjModel for drawing: the body of its subject with the very
  body and geom fields the simulation used (``Replay.lane_inputs.body``), its scene (platform,
  wall, railing from the fall's scene parameters), a floor checkered in 0.5 m squares and a
  light;
* ``render_frames(rp, indices, view=...)``: RGB frames (numpy uint8) of trajectory samples;
* ``final_posture(rp, path)``: side and top views of the final posture (PNG);
* ``key_frames(rp, path)``: a strip of key frames (start, first contact, peak head force, rest);
* ``animation(rp, path)``: the fall in real time as an animated GIF (Pillow) or MP4 (when
  imageio-ffmpeg is installed);
* ``write_mjcf(rp, path)``: the candidate as MJCF (native contacts, so MuJoCo's viewer can
  simulate it) with keyframes ``start`` (its initial state) and ``final`` (its final posture).

Offscreen OpenGL: ``MUJOCO_GL`` (egl, or osmesa) is chosen by fallsweep._jaxenv before MuJoCo
is imported when the machine has no screen; ``.ci/run`` installs Mesa's EGL where missing.
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

from pathlib import Path

import mujoco
import numpy as np

from fallsweep.body.anthropometry import Subject
from fallsweep.body.environment import Environment

#: named views: (azimuth deg, elevation deg, distance m); falls go toward +x
VIEWS = {"side": (90.0, -12.0, 4.2), "top": (90.0, -89.0, 5.0), "front": (180.0, -15.0, 4.2),
         "oblique": (135.0, -25.0, 4.5)}


class RenderError(RuntimeError):
    """No offscreen OpenGL context could be made (one line saying how to install one)."""


def subject_of(rp) -> Subject:
    r = rp.table_row
    s = rp.config.subject
    st = float(r["param.stature_m"]) if "param.stature_m" in r.index else s.stature_m
    ms = float(r["param.mass_kg"]) if "param.mass_kg" in r.index else s.mass_kg
    return Subject(st, ms, s.sex)


def environment_of(rp) -> Environment:
    """The fall's scene from its (possibly swept) scene parameters."""
    sp = rp.lane_inputs.params.scene
    on = lambda x: float(x) > 0.5
    return Environment(
        platform_height_m=float(sp.platform_height_m) if on(sp.platform_on) else None,
        platform_edge_x_m=float(sp.platform_edge_x_m),
        wall_x_m=float(sp.wall_x_m) if on(sp.wall_on) else None,
        railing=(float(sp.railing_x_m), float(sp.railing_z_m), float(sp.railing_radius_m))
        if on(sp.railing_on) else None)


def _spec(rp, native_contacts: bool = False) -> mujoco.MjSpec:
    from fallsweep.body.builder import build_spec

    spec, _ = build_spec(subject_of(rp), environment_of(rp), dt=rp.dt,
                         native_contacts=native_contacts, rom_set=rp.config.simulation.rom_set)
    return spec


def scene_model(rp, width: int = 1280, height: int = 960) -> mujoco.MjModel:
    spec = _spec(rp)
    tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                           rgb1=[0.82, 0.82, 0.78], rgb2=[0.68, 0.68, 0.64])
    mat = spec.add_material(name="grid", texrepeat=[1, 1], texuniform=True, reflectance=0.05)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=256, height=256,
                     rgb1=[0.85, 0.9, 0.95], rgb2=[0.35, 0.45, 0.6])
    plat = spec.geom("platform")
    if plat.rgba[3] > 0:
        plat.rgba = [0.78, 0.74, 0.68, 1.0]
    floor = spec.geom("floor")
    floor.material = "grid"
    floor.rgba = [1, 1, 1, 1]
    spec.worldbody.add_light(pos=[0.5, -2.0, 6.0], dir=[0.0, 0.3, -1.0], diffuse=[0.7, 0.7, 0.7],
                             castshadow=True)
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.55, 0.55, 0.55]
    spec.visual.global_.offwidth = width
    spec.visual.global_.offheight = height
    m = spec.compile()
    body = rp.lane_inputs.body
    m.body_pos[:] = np.asarray(body.body_pos, float)
    m.body_ipos[:] = np.asarray(body.body_ipos, float)
    m.body_mass[:] = np.asarray(body.body_mass, float)
    m.body_inertia[:] = np.asarray(body.body_inertia, float)
    m.geom_pos[: body.geom_pos.shape[0]] = np.asarray(body.geom_pos, float)
    m.geom_size[: body.geom_size.shape[0]] = np.asarray(body.geom_size, float)
    return m


def _renderer(m, height, width):
    try:
        return mujoco.Renderer(m, height, width)
    except Exception as exc:  # no GL context: say how to get one
        raise RenderError(
            f"offscreen rendering failed ({type(exc).__name__}: {exc}); install Mesa's EGL "
            "(Debian: apt-get install libegl1 libgl1-mesa-dri) or OSMesa (libosmesa6) and set "
            "MUJOCO_GL=egl or MUJOCO_GL=osmesa") from None


def _framing(rp, indices, fovy_deg: float = 45.0):
    """(lookat, distance) of a fixed camera that keeps the body in view over ``indices``."""
    x = rp.traj["xipos"][np.asarray(indices, int)].reshape(-1, 3)
    lo, hi = x.min(axis=0) - 0.4, x.max(axis=0) + 0.4
    lo[2] = min(lo[2], 0.0)
    center = 0.5 * (lo + hi)
    extent = float(np.max(hi - lo))
    return center, max(2.5, 1.15 * extent / np.tan(np.radians(fovy_deg) / 2) / 2 + 1.0)


def render_frames(rp, indices, view: str = "side", width: int = 640, height: int = 480,
                  model: mujoco.MjModel | None = None, follow: bool = False) -> list:
    """RGB frames of trajectory samples ``indices``.  The camera either follows the pelvis
    (``follow``) or stays fixed, framing the body over all of ``indices``."""
    if view not in VIEWS:
        raise ValueError(f"view: expected one of {', '.join(VIEWS)}, got {view!r}")
    m = scene_model(rp) if model is None else model
    d = mujoco.MjData(m)
    az, el, dist = VIEWS[view]
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.azimuth, cam.elevation, cam.distance = az, el, dist
    q = rp.traj["qpos"]
    pelvis = rp.traj["xipos"][:, 0, :]
    if not follow:
        center, fixed_dist = _framing(rp, indices, float(m.vis.global_.fovy))
        cam.lookat[:] = center
        cam.distance = fixed_dist if view != "top" else max(dist, fixed_dist)
    frames = []
    r = _renderer(m, height, width)
    try:
        for i in indices:
            d.qpos[:] = q[int(i)]
            mujoco.mj_forward(m, d)
            if follow:
                look = pelvis[int(i)]
                cam.lookat[:] = [look[0], look[1], look[2] * 0.7]
            r.update_scene(d, camera=cam)
            frames.append(r.render().copy())
    finally:
        r.close()
    return frames


def _save_figure(fig, path) -> Path:
    import matplotlib.pyplot as plt

    from fallsweep.plots import save_figure
    try:
        return save_figure(fig, path)
    finally:
        plt.close(fig)


def final_posture(rp, path, width: int = 640, height: int = 480) -> Path:
    """Side and top views of the final posture, one PNG."""
    import matplotlib.pyplot as plt

    m = scene_model(rp)
    last = len(rp.traj["qpos"]) - 1
    imgs = [render_frames(rp, [last], v, width, height, model=m, follow=True)[0]
            for v in ("side", "top")]
    r = rp.table_row
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    for ax, img, v in zip(axes, imgs, ("side view", "top view")):
        ax.imshow(img)
        ax.set_title(v, fontsize=10)
        ax.axis("off")
    fig.suptitle(f"final posture: {r.get('final.label', '?')}, status {r.get('status', '?')}, "
                 f"head peak {float(r.get('injury.head.peak_force_N', np.nan)) / 1e3:.1f} kN, "
                 f"t = {rp.traj['time_s'][-1]:.2f} s", fontsize=11)
    fig.tight_layout()
    return _save_figure(fig, path)


def key_frames(rp, path, view: str = "side", width: int = 480, height: int = 360) -> Path:
    """Start, first contact, peak head force and rest, side by side, one PNG."""
    import matplotlib.pyplot as plt

    times = rp.key_times()
    items = [(k, t) for k, t in times.items() if np.isfinite(t)]
    idx = [rp.frame_at(t) for _, t in items]
    imgs = render_frames(rp, idx, view, width, height)
    fig, axes = plt.subplots(1, len(imgs), figsize=(3.6 * len(imgs), 3.2))
    axes = np.atleast_1d(axes)
    for ax, img, (k, t) in zip(axes, imgs, items):
        ax.imshow(img)
        ax.set_title(f"{k}, t = {t:.3f} s", fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    return _save_figure(fig, path)


def animation(rp, path, fps: int = 25, view: str = "side", width: int = 480,
              height: int = 360) -> Path:
    """The fall in real time: GIF (Pillow) for ``*.gif``, MP4 for ``*.mp4`` (imageio-ffmpeg)."""
    path = Path(path)
    t = rp.traj["time_s"]
    want = np.arange(0.0, t[-1] + 1e-9, 1.0 / fps)
    idx = np.unique(np.clip(np.searchsorted(t, want), 0, len(t) - 1))
    frames = render_frames(rp, idx, view, width, height)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    try:
        if path.suffix.lower() == ".gif":
            from PIL import Image
            ims = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE, colors=128)
                   for f in frames]
            ims[0].save(tmp, save_all=True, append_images=ims[1:], duration=int(1000 / fps),
                        loop=0, optimize=False)
        elif path.suffix.lower() == ".mp4":
            try:
                import imageio.v2 as imageio
            except ImportError:
                raise ValueError("animation: MP4 needs imageio and imageio-ffmpeg; "
                                 "use a .gif path or pip install imageio imageio-ffmpeg") from None
            imageio.mimwrite(tmp, frames, fps=fps, macro_block_size=1)
        else:
            raise ValueError(f"animation: path must end in .gif or .mp4, got {path.name!r}")
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_mjcf(rp, path) -> Path:
    """The candidate as MJCF for MuJoCo's viewer (native contacts and joint limits, the body of
    this fall's subject, its scene) with keyframes ``start`` and ``final``."""
    import os
    import tempfile

    spec = _spec(rp, native_contacts=True)
    q, v = rp.traj["qpos"], rp.traj["qvel"]
    spec.add_key(name="start", qpos=q[0].tolist(), qvel=v[0].tolist(), time=0.0)
    spec.add_key(name="final", qpos=q[-1].tolist(), time=float(rp.traj["time_s"][-1]))
    spec.compile()
    from fallsweep.body.builder import spec_to_xml

    xml = spec_to_xml(spec)          # the keyframes exactly (to_xml keeps 6 digits)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".xml.tmp")
    with os.fdopen(fd, "w") as f:
        f.write(xml)
    os.replace(tmp, path)
    return path
