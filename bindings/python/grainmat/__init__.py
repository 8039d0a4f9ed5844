"""Python bindings for the grainmat C ABI (ctypes + numpy).

Conventions are those of the C ABI (include/grainmat.h): SI units, tension positive, Voigt order
(xx, yy, xy) with engineering shear, tangent ``D[i, j] = dsigma_i / deps_j``. ``p`` and ``eps_v``
in the state are compression positive.

The shared library is, in this order: the environment variable ``GRAINMAT_LIB`` (path to
``libgrainmat.so``); a ``libgrainmat.so`` beside this file (a wheel built with the library copied
into the package); ``target/release/libgrainmat.so`` of the repository holding this file (a source
checkout or ``pip install -e``); else ``libgrainmat.so`` on the dynamic loader's search path
(``LD_LIBRARY_PATH``, the ldconfig cache).

Threads: a :class:`Model` may be shared by threads; a :class:`Point` is used by one thread at a
time. Every failing call raises :class:`GrainmatError` carrying the status and message; the
message of the calling thread's last failure is also :func:`last_error`. A status code this
binding does not know (a newer library) still raises, named by the library's ``gm_status_name``
when it has one, else ``GM_STATUS_<code>``.
"""

import ctypes as _c
import json as _json
import os as _os
from pathlib import Path as _Path

import numpy as _np

__all__ = [
    "GrainmatError", "Model", "Point", "BatchResult", "abi_version", "version", "library_path",
    "critical_band", "last_error", "status_name",
    "TANGENT_ELASTIC", "TANGENT_CONSISTENT", "TANGENT_SECANT", "STATUS_NAMES", "RETRYABLE",
    "is_retryable",
]

# The one status table of the binding (include/grainmat.h's GM_* codes). Codes added later by the
# library are named by its gm_status_name (if exported) through status_name().
STATUS_NAMES = {
    0: "GM_OK", 1: "GM_ERR_NULL_ARGUMENT", 2: "GM_ERR_INVALID_SCENE", 3: "GM_ERR_INVALID_INPUT",
    4: "GM_ERR_RVE_FAILURE", 5: "GM_ERR_BUFFER_TOO_SMALL", 6: "GM_ERR_VERSION_MISMATCH",
    7: "GM_ERR_CORRUPT_DATA", 8: "GM_ERR_INVALID_STATE", 9: "GM_ERR_IO", 10: "GM_ERR_INTERNAL",
    11: "GM_ERR_INCREMENT_TOO_LARGE",
}
# Statuses a smaller strain increment can cure (gm_status_is_retryable): a host cuts back on
# these and stops on the others.
RETRYABLE = frozenset({4, 11})
for _k, _v in STATUS_NAMES.items():
    globals()[_v[3:] if _v != "GM_OK" else "OK"] = _k
TANGENT_ELASTIC, TANGENT_CONSISTENT, TANGENT_SECANT = 0, 1, 2
_TANGENTS = {"elastic": 0, "consistent": 1, "secant": 2}


class GrainmatError(Exception):
    """A grainmat call failed: ``status`` (int, a ``GM_*`` value), ``name`` and ``message``."""

    def __init__(self, status, message):
        self.status = int(status)
        self.name = status_name(self.status)
        self.message = message
        super().__init__(f"{self.name} ({self.status}): {message}")


def library_path():
    """Path of the shared library that will be loaded (a bare file name: the loader's search)."""
    env = _os.environ.get("GRAINMAT_LIB")
    if env:
        return _Path(env)
    here = _Path(__file__).resolve().parent
    for candidate in (here / "libgrainmat.so",
                      here.parents[1] / "target" / "release" / "libgrainmat.so"):
        if candidate.exists():
            return candidate
    return _Path("libgrainmat.so")


_P = _c.c_void_p
_D = _c.POINTER(_c.c_double)
_SZ = _c.POINTER(_c.c_size_t)
_ST = _c.c_uint32


def _load():
    path = library_path()
    bare = path.parent == _Path(".") and not str(path).startswith(".")
    if not bare and not path.exists():
        raise OSError(f"grainmat library not found at {path} (build it with `cargo build --release` "
                      "or set GRAINMAT_LIB)")
    try:
        lib = _c.CDLL(str(path))
    except OSError as e:
        if not bare:
            raise
        raise OSError(f"grainmat library not found: GRAINMAT_LIB is unset, no libgrainmat.so beside "
                      f"the package or in the repository's target/release, none on the loader's "
                      f"path ({e}); build it with `cargo build --release` or set GRAINMAT_LIB") from e
    sig = {
        "gm_abi_version": (_c.c_uint32, []),
        "gm_version_string": (_c.c_char_p, []),
        "gm_model_new": (_ST, [_c.c_char_p, _c.POINTER(_P)]),
        "gm_model_free": (None, [_P]),
        "gm_model_law": (_c.c_char_p, [_P]),
        "gm_model_state_count": (_ST, [_P, _SZ]),
        "gm_state_names": (_ST, [_P, _c.c_char_p, _c.c_size_t, _SZ]),
        "gm_init_point": (_ST, [_P, _c.c_uint64, _c.POINTER(_P)]),
        "gm_point_free": (None, [_P]),
        "gm_update": (_ST, [_P, _D, _D, _D, _D]),
        "gm_update_tangent": (_ST, [_P, _D, _c.c_uint32, _D, _D, _D]),
        "gm_commit": (_ST, [_P]),
        "gm_revert": (_ST, [_P]),
        "gm_update_batch": (_ST, [_c.POINTER(_P), _c.c_size_t, _D, _D, _D, _D, _c.POINTER(_ST)]),
        "gm_commit_batch": (_ST, [_c.POINTER(_P), _c.c_size_t]),
        "gm_revert_batch": (_ST, [_c.POINTER(_P), _c.c_size_t]),
        "gm_state": (_ST, [_P, _D, _c.c_size_t, _SZ]),
        "gm_stress": (_ST, [_P, _D]),
        "gm_point_save": (_ST, [_P, _c.POINTER(_c.c_uint8), _c.c_size_t, _SZ]),
        "gm_point_load": (_ST, [_P, _c.POINTER(_c.c_uint8), _c.c_size_t, _c.POINTER(_P)]),
        "gm_point_particles": (_ST, [_P, _D, _c.c_size_t, _SZ]),
        "gm_point_contacts": (_ST, [_P, _D, _c.c_size_t, _SZ]),
        "gm_critical_band": (_ST, [_D, _c.c_double, _D]),
        "gm_last_error": (_c.c_size_t, [_c.c_char_p, _c.c_size_t]),
    }
    for name, (res, args) in sig.items():
        f = getattr(lib, name)
        f.restype = res
        f.argtypes = args
    # optional (newer libraries): const char *gm_status_name(gm_status)
    if hasattr(lib, "gm_status_name"):
        lib.gm_status_name.restype = _c.c_char_p
        lib.gm_status_name.argtypes = [_ST]
    if hasattr(lib, "gm_state_value"):
        lib.gm_state_value.restype = _ST
        lib.gm_state_value.argtypes = [_P, _c.c_size_t, _c.POINTER(_c.c_double)]
    if hasattr(lib, "gm_model_warnings"):
        lib.gm_model_warnings.restype = _ST
        lib.gm_model_warnings.argtypes = [_P, _c.c_char_p, _c.c_size_t, _SZ]
    if hasattr(lib, "gm_status_is_retryable"):
        lib.gm_status_is_retryable.restype = _c.c_uint32
        lib.gm_status_is_retryable.argtypes = [_ST]
    return lib


_lib = _load()


def status_name(status):
    """Name of a ``gm_status`` code: the library's own ``gm_status_name`` when it exports one,
    else this binding's table, else ``GM_STATUS_<code>`` (never raises)."""
    status = int(status)
    f = getattr(_lib, "gm_status_name", None) if _lib is not None else None
    if f is not None and 0 <= status < 2**32:
        name = f(status)
        if name:
            name = name.decode("utf-8", "replace")
            if name and "unknown" not in name.lower():
                return name
    return STATUS_NAMES.get(status, f"GM_STATUS_{status}")


def is_retryable(status):
    """Whether a smaller strain increment can cure a failed call with this status (the library's
    ``gm_status_is_retryable`` when it exports one, else this binding's table)."""
    status = int(status)
    f = getattr(_lib, "gm_status_is_retryable", None) if _lib is not None else None
    if f is not None and 0 <= status < 2**32:
        return bool(f(status))
    return status in RETRYABLE


def last_error():
    """Message of the last failed grainmat call on this thread ("" if none)."""
    n = _lib.gm_last_error(None, 0)
    buf = _c.create_string_buffer(n)
    _lib.gm_last_error(buf, n)
    return buf.value.decode("utf-8", "replace")


_last_error = last_error  # the former private name


def _check(status):
    if status != 0:
        raise GrainmatError(status, _last_error())


def _dptr(a):
    return a.ctypes.data_as(_D)


def _vec3(x, what):
    a = _np.ascontiguousarray(x, dtype=_np.float64)
    if a.shape != (3,):
        raise ValueError(f"{what} must have shape (3,), got {a.shape}")
    return a


def abi_version():
    """ABI version of the loaded library (major*10000 + minor*100 + patch)."""
    return _lib.gm_abi_version()


def version():
    """Crate version string of the loaded library."""
    return _lib.gm_version_string().decode()


def critical_band(tangent, step_deg=0.5):
    """Loss-of-ellipticity check of a 3x3 tangent (Voigt xx, yy, xy, engineering shear, Pa):
    returns (min det A (Pa^2), critical normal angle (deg), band inclination from x (deg)).
    min det A <= 0: a shear band of that orientation is admissible (Rice 1976)."""
    t = _np.ascontiguousarray(tangent, dtype=_np.float64)
    if t.shape != (3, 3):
        raise ValueError(f"tangent must have shape (3, 3), got {t.shape}")
    out = _np.zeros(3)
    _check(_lib.gm_critical_band(_dptr(t), float(step_deg), _dptr(out)))
    return float(out[0]), float(out[1]), float(out[2])


def _tangent_code(tangent):
    if isinstance(tangent, str):
        if tangent not in _TANGENTS:
            raise ValueError(f"tangent must be one of {sorted(_TANGENTS)}, got {tangent!r}")
        return _TANGENTS[tangent]
    return int(tangent)


_NOT_WRITTEN = 0xFFFFFFFF


class BatchResult(tuple):
    """Result of :meth:`Model.update_batch`: unpacks as ``(stress, tangent, step_ratio, each)``;
    ``status`` is the call's overall ``gm_status`` (``OK`` = 0 only if every point succeeded,
    else the first failing point's), ``message`` its ``gm_last_error`` text, ``ok`` a bool."""

    def __new__(cls, stress, tangent, step_ratio, each, status, message):
        self = super().__new__(cls, (stress, tangent, step_ratio, each))
        self.stress, self.tangent, self.step_ratio, self.each = stress, tangent, step_ratio, each
        self.status = int(status)
        self.message = message
        return self

    @property
    def ok(self):
        return self.status == 0

    @property
    def name(self):
        return status_name(self.status)

    def raise_if_failed(self):
        if self.status != 0:
            raise GrainmatError(self.status, self.message)


class Model:
    """A constitutive model built from a scene (TOML/JSON text, or a dict turned into JSON).
    Immutable; may be shared by threads."""

    def __init__(self, scene):
        if isinstance(scene, dict):
            scene = _json.dumps(scene)
        h = _P()
        _check(_lib.gm_model_new(scene.encode("utf-8"), _c.byref(h)))
        self._h = h
        self.law = _lib.gm_model_law(h).decode()
        n = _c.c_size_t()
        _check(_lib.gm_model_state_count(h, _c.byref(n)))
        self.state_count = n.value
        w = _c.c_size_t()
        _check(_lib.gm_state_names(h, None, 0, _c.byref(w)))
        buf = _c.create_string_buffer(w.value)
        _check(_lib.gm_state_names(h, buf, w.value, _c.byref(w)))
        self.state_names = buf.value.decode().split("\n") if buf.value else []
        # the scene's warnings (settings that run but may surprise); [] with older libraries
        self.warnings = []
        if hasattr(_lib, "gm_model_warnings"):
            _check(_lib.gm_model_warnings(h, None, 0, _c.byref(w)))
            buf = _c.create_string_buffer(w.value)
            _check(_lib.gm_model_warnings(h, buf, w.value, _c.byref(w)))
            self.warnings = buf.value.decode().split("\n") if buf.value else []

    def __del__(self):
        h = getattr(self, "_h", None)
        if h is not None and _lib is not None:
            _lib.gm_model_free(h)
            self._h = None

    def point(self, point_id=0):
        """A new material point in the initial state."""
        h = _P()
        _check(_lib.gm_init_point(self._h, int(point_id), _c.byref(h)))
        return Point(h, self)

    def load(self, data):
        """A point from bytes written by :meth:`Point.save` (same law, compatible version)."""
        data = bytes(data)
        buf = (_c.c_uint8 * max(len(data), 1)).from_buffer_copy(data or b"\0")
        h = _P()
        _check(_lib.gm_point_load(self._h, buf, len(data), _c.byref(h)))
        return Point(h, self)

    @staticmethod
    def _handles(points):
        arr = (_P * max(len(points), 1))()
        for k, p in enumerate(points):
            arr[k] = p._h
        return arr

    def update_batch(self, points, dstrain, raise_on_error=True):
        """Update distinct points in parallel (the pool of the first point's model), one
        ``gm_update_batch`` call.

        ``dstrain``: (n, 3) total increments. Returns a :class:`BatchResult`, which unpacks as
        ``(stress (n,3), tangent (n,3,3), step_ratio (n,), each (n,))`` and also carries the
        call's overall ``status`` and ``message``; rows of failed points are NaN.

        With ``raise_on_error`` (default) any failure raises :class:`GrainmatError` (after all
        points were processed). With ``raise_on_error=False`` failures of single points are
        reported in ``each`` and ``status``/``message`` instead; a refused call (NULL or
        repeated points: nothing was computed, no per-point status exists) raises anyway."""
        n = len(points)
        de = _np.ascontiguousarray(dstrain, dtype=_np.float64)
        if de.size != 3 * n:
            raise ValueError(f"dstrain must have shape ({n}, 3), got {de.shape}")
        de = de.reshape(n, 3)
        s = _np.full((n, 3), _np.nan)
        t = _np.full((n, 3, 3), _np.nan)
        r = _np.full(n, _np.nan)
        each = _np.full(n, _NOT_WRITTEN, dtype=_np.uint32)
        st = _lib.gm_update_batch(self._handles(points), n, _dptr(de), _dptr(s), _dptr(t), _dptr(r),
                                  each.ctypes.data_as(_c.POINTER(_ST)))
        msg = last_error() if st != 0 else ""
        if st != 0 and (raise_on_error or n == 0 or bool(_np.all(each == _NOT_WRITTEN))):
            raise GrainmatError(st, msg)
        if st == 0 and bool(_np.any(each != 0)):
            # the library said OK but a point did not: never hand that out as a success
            k = int(_np.flatnonzero(each != 0)[0])
            raise GrainmatError(int(each[k]) if each[k] != _NOT_WRITTEN else ERR_INTERNAL,
                                f"gm_update_batch returned GM_OK but point {k} has status "
                                f"{int(each[k])}")
        return BatchResult(s, t, r, each, st, msg)

    def commit_batch(self, points):
        _check(_lib.gm_commit_batch(self._handles(points), len(points)))

    def revert_batch(self, points):
        _check(_lib.gm_revert_batch(self._handles(points), len(points)))


class Point:
    """One material point; use from one thread at a time. Create with :meth:`Model.point`."""

    def __init__(self, handle, model):
        self._h = handle
        self.model = model

    def __del__(self):
        h = getattr(self, "_h", None)
        if h is not None and _lib is not None:
            _lib.gm_point_free(h)
            self._h = None

    def update(self, dstrain, tangent=None):
        """Integrate the total increment since the last commit. Returns ``(stress (3,),
        tangent (3,3), step_ratio)``. ``tangent``: None (the scene's), "elastic", "consistent",
        "secant" or a ``TANGENT_*`` code."""
        de = _vec3(dstrain, "dstrain")
        s = _np.empty(3)
        t = _np.empty((3, 3))
        r = _c.c_double()
        if tangent is None:
            _check(_lib.gm_update(self._h, _dptr(de), _dptr(s), _dptr(t), _c.byref(r)))
        else:
            _check(_lib.gm_update_tangent(self._h, _dptr(de), _tangent_code(tangent), _dptr(s),
                                          _dptr(t), _c.byref(r)))
        return s, t, r.value

    def commit(self):
        _check(_lib.gm_commit(self._h))

    def revert(self):
        _check(_lib.gm_revert(self._h))

    def stress(self):
        s = _np.empty(3)
        _check(_lib.gm_stress(self._h, _dptr(s)))
        return s

    def state(self):
        """Internal variables (latest state) in the order of ``model.state_names``."""
        v = _np.empty(max(self.model.state_count, 1))
        w = _c.c_size_t()
        _check(_lib.gm_state(self._h, _dptr(v), len(v), _c.byref(w)))
        return v[: w.value].copy()

    def state_value(self, name):
        """One internal variable of the latest state, by name or index (bitwise ``state()``'s
        entry; cheaper for counters such as ``dem_steps``)."""
        i = self.model.state_names.index(name) if isinstance(name, str) else int(name)
        if not hasattr(_lib, "gm_state_value"):
            return float(self.state()[i])
        v = _c.c_double()
        _check(_lib.gm_state_value(self._h, i, _c.byref(v)))
        return v.value

    def state_dict(self):
        return dict(zip(self.model.state_names, self.state().tolist()))

    def save(self):
        """The committed state as versioned bytes (see :meth:`Model.load`)."""
        w = _c.c_size_t()
        _check(_lib.gm_point_save(self._h, None, 0, _c.byref(w)))
        buf = (_c.c_uint8 * w.value)()
        _check(_lib.gm_point_save(self._h, buf, w.value, _c.byref(w)))
        return bytes(buf)

    def _doubles(self, fn, per):
        w = _c.c_size_t()
        _check(fn(self._h, None, 0, _c.byref(w)))
        v = _np.empty(max(w.value, 1))
        _check(fn(self._h, _dptr(v), len(v), _c.byref(w)))
        return v[: w.value].reshape(-1, per).copy()

    def particles(self):
        """(n, 3) array of x, y, r (m); empty for closed-form laws."""
        return self._doubles(_lib.gm_point_particles, 3)

    def contacts(self):
        """(n, 5) array of x1, y1, x2, y2 (m), fn (N); empty for closed-form laws."""
        return self._doubles(_lib.gm_point_contacts, 5)
