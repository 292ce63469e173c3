"""Programs kept on disk, so that a later process skips tracing, lowering and compiling.

JAX's persistent compilation cache (`runtime.use_compilation_cache`) keeps what XLA
compiles, but a new process must still trace the Python function and lower it to find the
cache key; for `gearjax simulate` that is several seconds of every run. `cached` keeps
the traced and lowered program itself (`jax.export`, serialised StableHLO) beside the
compilation cache, with XLA's compiled executable where it can be kept (`_compile`),
keyed by everything that fixes the trace and the code: the function, the structure and
the non-array values of its arguments, the shapes and dtypes of the arrays, the source of
gearjax, the versions of JAX, diffrax and equinox, equinox's error mode, the backend, the
device and the processor's instruction set. A later call with the same key loads the
executable and runs it; where there is none, or it does not load or run, it runs the
traced program, whose compiled code then comes from the compilation cache. A call whose
arguments or program cannot be keyed or exported safely (a non-array value without a
stable description, a program holding a host callback) runs the function as it is, so
the results are the same either way.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import os
import pickle
import platform
import re
import sys
import tempfile
import types
import warnings

import numpy as np

FOLDER = "gearjax-programs"  # inside the compilation-cache folder


class _Uncacheable(Exception):
    pass


@functools.lru_cache(maxsize=1)
def _environment() -> str:
    """What fixes every trace besides the arguments: gearjax's source and the libraries."""
    from importlib.metadata import version  # diffrax's without importing it (0.3 s)

    import equinox
    import equinox._errors as eqx_errors
    import jax
    import jaxlib

    h = hashlib.sha256()
    root = os.path.dirname(os.path.abspath(__file__))
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        for name in sorted(filenames):
            if name.endswith(".py"):
                path = os.path.join(dirpath, name)
                h.update(os.path.relpath(path, root).encode())
                with open(path, "rb") as f:
                    h.update(f.read())
    device = jax.devices()[0]
    parts = (jax.__version__, jaxlib.__version__, version("diffrax"), equinox.__version__,
             getattr(eqx_errors, "EQX_ON_ERROR", "?"), str(jax.config.jax_enable_x64),
             jax.default_backend(), device.client.platform_version, device.device_kind, _processor(), sys.version)
    h.update(repr(parts).encode())
    return h.hexdigest()


def _processor() -> str:
    """The processor, as far as compiled code depends on it: the machine type and, on
    Linux, the instruction-set flags of the first CPU (XLA compiles for the host's), so a
    cache folder shared by machines of different CPUs gives each its own programs."""
    flags = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    flags = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{platform.machine()} {flags}"


def _describe(leaf) -> str:
    """A description of a non-array argument that is the same in every process, or
    `_Uncacheable`."""
    if leaf is None or isinstance(leaf, (bool, int, float, complex, str, bytes, np.generic)):
        return f"{type(leaf).__name__}:{leaf!r}"
    if dataclasses.is_dataclass(leaf) and not isinstance(leaf, type):  # an equinox Module of static values
        cls = type(leaf)
        name = f"{cls.__module__}.{cls.__qualname__}"
        if "<" in name:
            raise _Uncacheable(name)
        fields = ", ".join(f"{f.name}={_describe(getattr(leaf, f.name, None))}" for f in dataclasses.fields(leaf))
        return f"{name}({fields})"
    if isinstance(leaf, (tuple, list)):
        return f"{type(leaf).__name__}({', '.join(_describe(v) for v in leaf)})"
    if isinstance(leaf, enum.Enum):
        return f"{type(leaf).__module__}.{type(leaf).__qualname__}.{leaf.name}"
    if isinstance(leaf, (types.FunctionType, type)):
        name = f"{leaf.__module__}.{leaf.__qualname__}"
        if "<" in name:  # a lambda or a local function: no stable name
            raise _Uncacheable(name)
        return name
    raise _Uncacheable(type(leaf).__name__)


def _key(name: str, args, kwargs) -> tuple[str, list, object]:
    import equinox as eqx
    import jax

    leaves, treedef = jax.tree_util.tree_flatten(args)
    desc, arrays = [], []
    for x in leaves:
        if eqx.is_array(x):
            arrays.append(x)
            desc.append(f"array:{np.dtype(x.dtype).str}{tuple(x.shape)}")
        else:
            desc.append(_describe(x))
    structure = repr(treedef)
    kw = repr(sorted((k, _describe(v)) for k, v in kwargs.items()))
    if " at 0x" in structure:  # an object without a stable description in the structure
        raise _Uncacheable("structure")
    h = hashlib.sha256(repr((name, structure, desc, kw, _environment())).encode()).hexdigest()
    return h, arrays, treedef


def _folder() -> str | None:
    import jax

    d = jax.config.jax_compilation_cache_dir
    return os.path.join(d, FOLDER) if d else None


_loaded: dict = {}  # key -> (callable, skeleton), for this process
_refused: set = set()  # keys whose program cannot be exported, for this process


def cached(fn, *, holds_checks: bool = False):
    """`fn` (jitted, e.g. with `eqx.filter_jit`: array arguments traced, every other
    argument and every keyword argument static) as a callable whose traced program is taken
    from or put into the program cache when JAX's compilation cache is on
    (`runtime.use_compilation_cache`); otherwise, or when a call cannot be cached (module
    docstring), it calls `fn` itself.

    `holds_checks`: `fn`'s program holds equinox's runtime checks (`eqx.error_if`), which
    are host callbacks unless equinox returns NaN instead (`EQX_ON_ERROR=nan`, as
    `gearjax simulate` sets for its own process); with other settings such a program
    cannot be exported, and the cache is not tried."""

    def call(*args, **kwargs):
        return _call(fn, args, kwargs, holds_checks)

    call.__name__ = getattr(fn, "__name__", "program")
    call.__doc__ = getattr(fn, "__doc__", None)
    return call


def _checks_return_nan() -> bool:
    try:
        import equinox._errors as eqx_errors
    except ImportError:  # pragma: no cover - equinox moved it: take the checks as callbacks
        return False
    return getattr(eqx_errors, "EQX_ON_ERROR", None) == "nan"


def _call(fn, args, kwargs, holds_checks):
    folder = _folder()
    if folder is None or (holds_checks and not _checks_return_nan()):
        return fn(*args, **kwargs)
    name = f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', getattr(fn, '__name__', repr(fn)))}"
    try:
        key, arrays, treedef = _key(name, args, kwargs)
    except _Uncacheable:
        return fn(*args, **kwargs)
    if key in _refused:
        return fn(*args, **kwargs)
    entry = _loaded.get(key) or _read(folder, key)
    if entry is None:
        made = _export(fn, args, kwargs, arrays, treedef)
        if made is None:
            _refused.add(key)
            return fn(*args, **kwargs)
        entry, blob = made
        _write(folder, key, blob)
    _loaded[key] = entry
    call, skeleton = entry
    return _fill(skeleton, call(*arrays))


def _export(fn, args, kwargs, arrays, treedef):
    """`((callable, skeleton), file contents)`, or None when the program cannot be kept."""
    import equinox as eqx
    import jax
    from jax import export

    leaves = jax.tree_util.tree_leaves(args)
    slots = [i for i, x in enumerate(leaves) if eqx.is_array(x)]
    box = {}

    def flat(*xs):
        full = list(leaves)
        for i, x in zip(slots, xs):
            full[i] = x
        out = fn(*jax.tree_util.tree_unflatten(treedef, full), **kwargs)
        box["skeleton"] = jax.tree_util.tree_map(
            lambda y: jax.ShapeDtypeStruct(y.shape, y.dtype) if eqx.is_array(y) else y, out)
        return [y for y in jax.tree_util.tree_leaves(out) if eqx.is_array(y)]

    label = getattr(fn, "__name__", "program")
    flat.__name__ = flat.__qualname__ = label  # the compiled program's name
    # every input strongly typed: a deserialised program returns its results without JAX's
    # weak-type flag, so a weak input would give the next call another key
    specs = [jax.ShapeDtypeStruct(np.shape(x), x.dtype) for x in arrays]
    try:
        exported = export.export(jax.jit(flat))(*specs)
        skeleton = box["skeleton"]
        compiled, executable = _compile(_callable(exported, label), specs, exported.mlir_module())
        blob = pickle.dumps((label, bytes(exported.serialize()), skeleton, executable))
    except Exception:  # noqa: BLE001 - a host callback, an unpicklable static value, no `flatbuffers`
        return None
    return (compiled, skeleton), blob


def _compile(run, specs, module: str):
    """`run` compiled for `specs`, and its executable serialised (`_load` reads it), or None
    where it cannot be kept: a backend that cannot serialise it, a call to a library other
    than LAPACK (its functions might not be registered in the process that loads it, which
    would crash there), or XLA's code taken from the compilation cache (an executable read
    from the cache serialises without its compiled functions: calling it after loading
    fails, "Function ... not found")."""
    import jax
    from jax.experimental import serialize_executable

    hits = []

    def listen(event, **kw):
        if event == "/jax/compilation_cache/cache_hits":
            hits.append(event)

    jax.monitoring.register_event_listener(listen)
    try:
        compiled = run.lower(*specs).compile()
    finally:
        jax.monitoring.unregister_event_listener(listen)
    targets = set(re.findall(r"custom_call @([\w.]+)", module))
    if hits or any(not t.startswith("lapack_") for t in targets):
        return compiled, None
    try:
        return compiled, (*serialize_executable.serialize(compiled), bool(targets))
    except Exception:  # noqa: BLE001 - a backend without serialisation: the traced program is kept
        return compiled, None


def _load(executable, fallback):
    """The compiled program from its serialised executable, or `fallback()` (the traced
    program, compiled from the compilation cache) where it cannot be loaded or its first
    call fails here.

    A program that calls LAPACK (a linear solve, an eigendecomposition) finds its
    functions only once JAX has registered them, which it does when it lowers such a call
    (and a deserialised program is not lowered): without that it crashes, so they are
    registered first, as `jax.export` does for an exported program."""
    if executable is None:
        return fallback()
    from jax.experimental import serialize_executable

    *serialised, lapack = executable
    try:
        if lapack:
            from jax._src.lax import linalg

            linalg.initialize_lapack()
        compiled = serialize_executable.deserialize_and_load(*serialised)
    except Exception:  # noqa: BLE001 - another device or runtime than the key describes, JAX moved it
        return fallback()
    state = {"call": None}

    def call(*xs):
        if state["call"] is not None:
            return state["call"](*xs)
        try:
            out = compiled(*xs)
        except Exception:  # noqa: BLE001 - an executable that does not run here: the traced program
            state["call"] = fallback()
            return state["call"](*xs)
        state["call"] = compiled
        return out

    return call


def _callable(exported, label):
    # one jitted wrapper per program: its later calls take JAX's fast dispatch path instead
    # of binding the exported call again (about 30 ms a call)
    import jax

    def run(*xs):
        return exported.call(*xs)

    run.__name__ = run.__qualname__ = label
    return jax.jit(run)


def _fill(skeleton, out):
    import jax

    it = iter(out)
    return jax.tree_util.tree_map(lambda y: next(it) if isinstance(y, jax.ShapeDtypeStruct) else y, skeleton)


def _read(folder, key):
    from jax import export

    path = os.path.join(folder, key + ".bin")
    try:
        with open(path, "rb") as f:
            label, blob, skeleton, executable = pickle.load(f)
        return _load(executable, lambda: _callable(export.deserialize(bytearray(blob)), label)), skeleton
    except FileNotFoundError:
        return None
    except Exception as e:  # noqa: BLE001 - a damaged or foreign file: trace afresh, replace it
        warnings.warn(f"program cache file {path} could not be read ({type(e).__name__}: {e}); tracing afresh",
                      stacklevel=3)
        return None


def _write(folder, key, blob):
    tmp = None
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, os.path.join(folder, key + ".bin"))  # atomic: a reader never sees half a file
    except OSError as e:
        if tmp is not None and os.path.exists(tmp):
            os.remove(tmp)
        warnings.warn(f"program cache folder {folder} cannot be written ({e.strerror}); the run is not affected",
                      stacklevel=3)
