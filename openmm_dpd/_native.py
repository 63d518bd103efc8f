"""The native route of the DPD pair force: the compiled OpenMM plugin (``native/``) and the
choice, by platform, of which route computes the pair force.

Two routes compute the same forces with the same noise:

* ``"numba"`` — an ``openmm.PythonForce`` that reads the Context's live velocities and calls
  the numba kernel (:mod:`openmm_dpd._kernels`).  Only the Reference and CPU platforms run a
  PythonForce synchronously, so it serves those two; it is their default, the route that
  needs no compiler (``python -m openmm_dpd.bench step --routes`` measures both).
* ``"native"`` — ``OpenMMDPD::DPDPairForce``, a C++ Force with a Reference kernel, a CPU
  kernel on the CPU platform's own threads, and one common-compute kernel that serves OpenCL
  and CUDA.  It is
  built at ``pip install`` where a C++ compiler is found (OpenCL plugin: with the OpenCL
  headers; CUDA plugin: with nvcc's toolkit and OpenMM's CUDA platform wheel).  Without it the
  package installs and runs on the numba route, and GPU platforms are refused with a message
  that says what to install.

Python reaches the plugin through a small C interface (ctypes) and the C++ pointers that
SWIG's ``.this`` gives; the ziggurat tables are handed over from :mod:`openmm_dpd._kernels`, so
the noise has one definition (``tests/test_native.py`` compares θ bit for bit).
"""

from __future__ import annotations

import ctypes
import functools
import json
from pathlib import Path

import numpy as np
import openmm

from . import _kernels
from .errors import InputError, SetupError

__all__ = [
    "NATIVE_PLATFORMS",
    "NUMBA_PLATFORMS",
    "ROUTES",
    "NativePairForce",
    "availability",
    "route_for",
]

NUMBA_PLATFORMS = ("Reference", "CPU")
NATIVE_PLATFORMS = ("OpenCL", "CUDA")
ROUTES = ("numba", "native")
PRECISIONS = ("single", "mixed", "double")
_LIBRARY = "libOpenMMDPD.so"
_PLUGINS = {"OpenCL": "libOpenMMDPDOpenCL.so", "CUDA": "libOpenMMDPDCUDA.so"}
_REINSTALL = "then reinstall the package (pip install -e . from its checkout)"
_WHAT_TO_INSTALL = {
    "OpenCL": "the OpenCL headers and loader (Debian: apt-get install ocl-icd-opencl-dev "
    f"opencl-c-headers; an OpenCL driver too, e.g. pocl-opencl-icd for the CPU), {_REINSTALL}",
    "CUDA": "the CUDA toolkit (nvcc on PATH) and OpenMM's CUDA platform, and build against "
    "it: pip install 'openmm[cuda13]==8.6.1' scikit-build-core, then pip install "
    "--no-build-isolation -e . (an isolated build sees no CUDA platform)",
}


def _library_dir() -> Path | None:
    """Where the build put the plugin: beside this file (a wheel) or in site-packages (an
    editable install, whose Python files stay in the checkout)."""
    import sysconfig

    for base in (Path(__file__).parent, Path(sysconfig.get_paths()["platlib"]) / "openmm_dpd"):
        if (base / "_lib" / "build_info.json").exists():
            return base / "_lib"
    return None


@functools.cache
def build_info() -> dict:
    """What the build made: ``openmm_version``, ``plugins`` (platform names) and ``notes``."""
    where = _library_dir()
    if where is None:
        return {"openmm_version": "", "plugins": [], "notes": ["the native plugin was not built"]}
    return json.loads((where / "build_info.json").read_text())


@functools.cache
def _load() -> ctypes.CDLL:
    """The plugin's library, its kernels registered with OpenMM (once per process)."""
    info = build_info()
    where = _library_dir()
    if where is None or not (where / _LIBRARY).exists():
        raise SetupError(
            "the native DPD plugin is not built (" + "; ".join(info["notes"]) + "): install a "
            f"C++ compiler (apt-get install g++), {_REINSTALL}"
        )
    running = openmm.version.full_version
    if info["openmm_version"] != running:
        raise SetupError(
            f"the native DPD plugin was built against OpenMM {info['openmm_version']} but "
            f"OpenMM {running} is running (their C++ ABIs differ); {_REINSTALL}"
        )
    library = ctypes.CDLL(str(where / _LIBRARY), mode=ctypes.RTLD_GLOBAL)
    openmm.Platform.loadPluginLibrary(str(where / _LIBRARY))
    for platform, name in _PLUGINS.items():
        if (where / name).exists() and platform in _openmm_platforms():
            openmm.Platform.loadPluginLibrary(str(where / name))
    _declare(library)
    return library


def _openmm_platforms() -> list[str]:
    return [
        openmm.Platform.getPlatform(k).getName() for k in range(openmm.Platform.getNumPlatforms())
    ]


def _declare(lib: ctypes.CDLL) -> None:
    p, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    ip, dp = ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)
    lib.dpd_last_error.restype = ctypes.c_char_p
    lib.dpd_built_against.restype = ctypes.c_char_p
    lib.dpd_force_create.argtypes = [
        i,
        ip,
        ip,
        ip,
        i,
        dp,
        dp,
        dp,
        i,
        d,
        d,
        dp,
        dp,
        ctypes.POINTER(p),
    ]
    lib.dpd_force_add_frame.argtypes = [p, i, ip]
    lib.dpd_force_add_to_system.argtypes = [p, p, ip]
    lib.dpd_force_delete.argtypes = [p]
    lib.dpd_force_set_compute_virial.argtypes = [p, i]
    lib.dpd_force_set_shearing.argtypes = [p, i, d]
    lib.dpd_force_last.argtypes = [p, p, ip, ctypes.POINTER(ctypes.c_longlong), dp, dp]
    lib.dpd_gaussian_many.argtypes = [
        ctypes.c_uint64,
        ctypes.c_uint64,
        i,
        ctypes.POINTER(ctypes.c_longlong),
        ctypes.POINTER(ctypes.c_longlong),
        dp,
        dp,
        dp,
    ]


def _check(lib: ctypes.CDLL, status: int) -> None:
    if status:
        raise RuntimeError(lib.dpd_last_error().decode())


def _ints(values):
    """(pointer, array): the pointer is valid while the array is kept."""
    array = np.ascontiguousarray(values, dtype=np.int32)
    return array.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), array


def _doubles(values):
    """(pointer, array), as :func:`_ints`."""
    array = np.ascontiguousarray(values, dtype=np.float64)
    return array.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), array


def availability(platform: str) -> str | None:
    """None where the native route can run on ``platform``, else what is missing and how to
    get it."""
    if platform not in _openmm_platforms():
        fix = {
            "OpenCL": "install an OpenCL driver (e.g. Debian's pocl-opencl-icd for the CPU, "
            "or the GPU vendor's)",
            "CUDA": "on a machine with an NVIDIA driver, install " + _WHAT_TO_INSTALL["CUDA"],
        }.get(platform, f"use one of {NUMBA_PLATFORMS + NATIVE_PLATFORMS}")
        return (
            f"OpenMM has no {platform} platform here (it has {', '.join(_openmm_platforms())}); "
            f"{fix}"
        )
    try:
        _load()
    except RuntimeError as error:
        return str(error)
    if platform in NATIVE_PLATFORMS and platform not in build_info()["plugins"]:
        notes = "; ".join(n for n in build_info()["notes"] if platform in n)
        return (
            f"the native DPD plugin was built without its {platform} kernel ({notes}); "
            f"install {_WHAT_TO_INSTALL[platform]}"
        )
    return None


def route_for(platform: str, route: str | None = None) -> str:
    """The pair-force route for ``platform``: ``route`` if given and possible, else numba on
    Reference/CPU and native on OpenCL/CUDA.  Raises ValueError naming what to install."""
    known = NUMBA_PLATFORMS + NATIVE_PLATFORMS
    if platform not in known:
        raise InputError(f"platform {platform!r} is not supported; use one of {known}")
    if route is not None and route not in ROUTES:
        raise InputError(f"route {route!r} is not known; use one of {ROUTES}")
    chosen = route or ("numba" if platform in NUMBA_PLATFORMS else "native")
    if chosen == "numba" and platform not in NUMBA_PLATFORMS:
        raise InputError(
            f"the numba route runs on {' and '.join(NUMBA_PLATFORMS)} only (its PythonForce "
            f"reads the Context mid-step); {platform} needs the native route"
        )
    if chosen == "native":
        missing = availability(platform)
        if missing is not None:
            raise SetupError(
                f"platform {platform!r} is not available to the DPD pair force: {missing}"
            )
    return chosen


def platform_properties(platform: str, precision: str | None) -> dict[str, str]:
    """OpenCL/CUDA properties: the precision, mixed unless asked (OpenMM's own default there,
    single, would keep the integrator's positions and velocities in single precision too)."""
    if platform not in NATIVE_PLATFORMS:
        if precision is not None:
            raise InputError(
                f"precision = {precision!r} applies to OpenCL and CUDA; {platform} has no "
                "such setting"
            )
        return {}
    precision = precision or "mixed"
    if precision not in PRECISIONS:
        raise InputError(f"precision {precision!r} is not known; use one of {PRECISIONS}")
    return {"Precision": precision}


class NativePairForce:
    """An ``OpenMMDPD::DPDPairForce`` handed to a System (which then owns it)."""

    def __init__(self, system: openmm.System, tables: dict, body_frames, conservative: bool,
                 seed: int, kT: float) -> None:  # fmt: skip
        lib = _load()
        n = len(tables["type"])
        handle = ctypes.c_void_p()
        keep = [_ints(tables[k]) for k in ("type", "body", "key")]
        floats = [_doubles(tables[k]) for k in ("gamma", "a", "r_cut")]
        zig = [_doubles(_kernels._ZIG_X), _doubles(_kernels._ZIG_F)]
        _check(
            lib,
            lib.dpd_force_create(
                n, keep[0][0], keep[1][0], keep[2][0], int(tables["gamma"].shape[0]),
                floats[0][0], floats[1][0], floats[2][0], int(conservative), float(seed),
                float(kT), zig[0][0], zig[1][0], ctypes.byref(handle),
            ),
        )  # fmt: skip
        for frame in body_frames:
            pointer, _array = _ints(frame)
            _check(lib, lib.dpd_force_add_frame(handle, len(frame), pointer))
        index = ctypes.c_int()
        _check(
            lib,
            lib.dpd_force_add_to_system(
                handle, ctypes.c_void_p(int(system.this)), ctypes.byref(index)
            ),
        )
        self.pointer = handle.value
        self.n_particles = n
        self.shear_rate: float | None = None
        self.index = index.value
        self.force = system.getForce(index.value)  # a SWIG view of it, for groups and names

    def set_shearing(self, rate: float) -> None:
        """Lees–Edwards shear: the force declares the context parameter ``dpd_shear_rate``
        (default ``rate``) and adds the image velocity γ̇ L_y across the sliding y face.
        Before a Context is made."""
        lib = _load()
        _check(lib, lib.dpd_force_set_shearing(ctypes.c_void_p(self.pointer), 1, float(rate)))
        self.shear_rate = float(rate)

    def set_compute_virial(self, compute: bool) -> None:
        _load().dpd_force_set_compute_virial(ctypes.c_void_p(self.pointer), int(compute))

    def last(self, context: openmm.Context, forces: bool = False):
        """(step, virial (2, 3, 3), forces (N, 3) or None) of the last evaluation in
        ``context``, or None before the first."""
        lib = _load()
        found = ctypes.c_int()
        step = ctypes.c_longlong()
        virial = np.zeros(12)
        out = np.zeros((self.n_particles, 3)) if forces else None
        _check(
            lib,
            lib.dpd_force_last(
                ctypes.c_void_p(self.pointer), ctypes.c_void_p(int(context.this)),
                ctypes.byref(found), ctypes.byref(step),
                virial.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                None if out is None else out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
            ),
        )  # fmt: skip
        if not found.value:
            return None
        tensors = np.stack(
            [_kernels._voigt_to_tensor(virial[:6]), _kernels._voigt_to_tensor(virial[6:])]
        )
        return int(step.value), tensors, out


def pair_gaussian(seed: int, step: int, i, j) -> np.ndarray:
    """θ_ij of one step from the plugin's own noise (the C++ of ``native/common/dpd_noise.h``)."""
    lib = _load()
    i_arr, j_arr = np.broadcast_arrays(np.asarray(i, np.int64), np.asarray(j, np.int64))
    i_arr, j_arr = np.ascontiguousarray(i_arr.ravel()), np.ascontiguousarray(j_arr.ravel())
    out = np.empty(i_arr.shape[0])
    x, f = np.ascontiguousarray(_kernels._ZIG_X), np.ascontiguousarray(_kernels._ZIG_F)
    pointer = ctypes.POINTER(ctypes.c_longlong)
    lib.dpd_gaussian_many(
        int(seed), int(step), len(out),
        i_arr.ctypes.data_as(pointer), j_arr.ctypes.data_as(pointer),
        x.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
        f.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
        out.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
    )  # fmt: skip
    return out
