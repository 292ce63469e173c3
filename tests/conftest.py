import os
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
# Persistent compilation cache: the suite compiles the simulator a handful of times; on a
# 2-core machine reusing compiled executables across runs saves minutes.
_cache = Path(os.environ.get("GEARJAX_JAX_CACHE", Path(__file__).resolve().parent.parent / ".jax_cache"))
jax.config.update("jax_compilation_cache_dir", str(_cache))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
# the command line, called in-process by the tests, uses the same folder, not the user's
os.environ.setdefault("GEARJAX_COMPILE_CACHE", str(_cache))

import pytest  # noqa: E402

import gearjax as gj  # noqa: E402

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"


@pytest.fixture(scope="session")
def thesis():
    """(gearbox, operating point) of the embedded thesis gearbox."""
    return gj.load_gearbox()
