"""Headless OpenGL selection for MuJoCo rendering.

dm_control reads ``MUJOCO_GL`` once, when it is first imported, and PyOpenGL fixes its
platform at its own first import, so the backend has to be chosen before either is
imported and cannot be switched afterwards in the same process. Every import of
dm_control in alda goes through :func:`import_suite`, which makes the choice on its first
call: importing alda probes nothing.

Policy: a ``MUJOCO_GL`` set by the user is respected. Otherwise EGL is used when an EGL
display can be initialised, else OSMesa when its library is installed. When neither works
the choice stays ``egl`` and the first environment construction raises one
:class:`~alda.errors.AldaError` that says what to install.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

from alda.errors import AldaError

_EGL_NAMES = ("libEGL.so.1", "libEGL.so")
_OSMESA_NAMES = ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")


def _egl_works() -> bool:
    """True when libEGL loads and some EGL display initialises (device or default)."""
    for name in _EGL_NAMES:
        try:
            egl = ctypes.CDLL(name)
        except OSError:
            continue
        try:
            egl.eglGetDisplay.restype = ctypes.c_void_p
            egl.eglGetDisplay.argtypes = [ctypes.c_void_p]
            egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
            egl.eglGetProcAddress.restype = ctypes.c_void_p
            egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
            # dm_control renders through an EGL *device* (no X server); check one exists.
            query = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
            if query:
                fn = ctypes.CFUNCTYPE(
                    ctypes.c_uint, ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_int)
                )(query)
                count = ctypes.c_int(0)
                if fn(0, None, ctypes.byref(count)) and count.value > 0:
                    return True
            display = egl.eglGetDisplay(None)
            if display and egl.eglInitialize(display, None, None):
                return True
        except (AttributeError, OSError):
            continue
    return False


def _osmesa_installed() -> bool:
    names = list(_OSMESA_NAMES)
    found = ctypes.util.find_library("OSMesa")
    if found:
        names.insert(0, found)
    for name in names:
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def configure_backend() -> str:
    """Choose ``MUJOCO_GL`` (egl, then osmesa) unless the user set it; return the choice."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        return chosen
    if "dm_control" in sys.modules:
        # Too late to influence dm_control; it has already picked its default.
        return "default"
    if _egl_works():
        chosen = "egl"
    elif _osmesa_installed():
        chosen = "osmesa"
    else:
        chosen = "egl"  # fails later with a clear message from render_error()
    os.environ["MUJOCO_GL"] = chosen
    if chosen in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    return chosen


def render_error(exc: BaseException) -> AldaError:
    """The one user-facing error for "no usable headless OpenGL"."""
    _discard_failed_context(exc)
    backend = os.environ.get("MUJOCO_GL", "<unset>")
    return AldaError(
        f"cannot open a headless OpenGL context for MuJoCo (MUJOCO_GL={backend}): "
        f"{type(exc).__name__}: {str(exc).rstrip('.')}. Install EGL (libegl1 plus a Mesa "
        "or NVIDIA driver) and use MUJOCO_GL=egl, or install OSMesa (libosmesa6) and use "
        "MUJOCO_GL=osmesa"
    )


def _discard_failed_context(exc: BaseException) -> None:
    """Free the half-built GL context of a failed attempt now, quietly. Its destructor
    calls the missing library again (PyOpenGL 4 raises NullFunctionError there), and left
    to interpreter exit that prints a 25-line traceback after the one-line error."""
    import gc
    import traceback

    hook = sys.unraisablehook
    sys.unraisablehook = lambda _: None
    try:
        traceback.clear_frames(exc.__traceback__)  # the frames hold the context
        gc.collect()
    finally:
        sys.unraisablehook = hook


def import_suite():
    """``dm_control.suite``, with the GL backend chosen first (on the first call); its
    import opens the GL backend, so failures there are GL's."""
    configure_backend()
    try:
        from dm_control import suite
    except Exception as exc:  # PyOpenGL raises AttributeError/ImportError without a library
        raise render_error(exc) from exc
    return suite


def upload_texture(physics, texture_id: int) -> None:
    """Send ``model.tex_data`` of one texture to this physics' GL context."""
    import mujoco

    with physics.contexts.gl.make_current() as ctx:
        # ctx.call runs on dm_control's render thread, where the context is current.
        ctx.call(
            mujoco.mjr_uploadTexture,
            physics.model.ptr,
            physics.contexts.mujoco.ptr,
            int(texture_id),
        )
