"""JAX process set-up, done once before JAX is first imported.

* XLA CPU flags: with jaxlib 0.10.x on CPU, MJX under ``vmap`` inside ``scan`` runs about 500x
  slower with the fusion emitters on and hangs at batch >= 64 with the concurrency-optimised
  scheduler (measured on this project's machines, 2026-12).  jaxlib 0.11.x aborts on the first
  flag, so the flags are set only for jaxlib 0.10.x, and never when the user already set them.
* MuJoCo's offscreen OpenGL: on a Linux machine without a screen (no DISPLAY / WAYLAND_DISPLAY)
  ``MUJOCO_GL=egl`` unless the user chose one (MuJoCo reads it when first imported).
* MJX's import prints "Failed to import warp" (and mujoco_warp) to stdout when the optional
  NVIDIA Warp back end is absent, which it always is for fallsweep: MJX is imported here once
  with those two lines dropped (anything else it prints goes through).
* JAX's persistent compilation cache (``FALLSWEEP_CACHE_DIR``, default ``~/.cache/fallsweep/jax``)
  so that a second process does not pay the 10-45 s MJX compile again.
"""

from __future__ import annotations

import os
import sys
from importlib import metadata

_CPU_FLAGS = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_cpu_enable_concurrency_optimized_scheduler=false",
)


def _jaxlib_version() -> tuple[int, int]:
    try:
        parts = metadata.version("jaxlib").split(".")
        return int(parts[0]), int(parts[1])
    except Exception:  # pragma: no cover - jaxlib missing or odd version string
        return (0, 0)


def configure() -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if _jaxlib_version()[:2] == (0, 10):
        for flag in _CPU_FLAGS:
            name = flag.split("=")[0]
            if name not in flags:
                flags = f"{flags} {flag}".strip()
        os.environ["XLA_FLAGS"] = flags
    cache = os.environ.get(
        "FALLSWEEP_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "fallsweep", "jax")
    )
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", cache)
    if (sys.platform.startswith("linux") and not os.environ.get("DISPLAY")
            and not os.environ.get("WAYLAND_DISPLAY")):
        os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")


def _import_mjx_quietly() -> None:
    import contextlib
    import io

    if "mujoco.mjx" in sys.modules:
        return
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            import mujoco.mjx  # noqa: F401
    finally:
        for line in buf.getvalue().splitlines():
            if not line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
                print(line)


configure()
_import_mjx_quietly()
