"""Input checks that work both eagerly (raise `ValueError`) and under `jit` (`eqx.error_if`).

Every check names the parameter, the offending value and what is allowed, so that a
user reading the message knows what to change.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(*xs) -> bool:
    """True when none of `xs` is a JAX tracer (so Python `if` on their values is allowed)."""
    leaves = jax.tree_util.tree_leaves(xs)
    return not any(isinstance(x, jax.core.Tracer) for x in leaves)


def check(bad, message: str, carrier=None):
    """Fail when `bad` is true.

    Eagerly (concrete `bad`): raise `ValueError(message)`. Under a JAX transformation:
    attach `eqx.error_if` to `carrier` and return it; the caller must use the returned
    value so the check is not optimised away. `message` may contain `{value}`, which is
    filled with the concrete value when available.
    """
    if is_concrete(bad):
        b = np.asarray(bad)
        if np.any(b):
            raise ValueError(message)
        return carrier
    if carrier is None:
        raise TypeError("check() under a transformation needs a carrier value to attach to")
    return eqx.error_if(carrier, jnp.any(bad), message)


def positive(name: str, value, unit: str = ""):
    """Raise unless `value` is finite and > 0 (eager only)."""
    v = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"{name} = {value!r}{(' ' + unit) if unit else ''} is not allowed: it must be a finite number > 0")


def finite(name: str, value, unit: str = ""):
    v = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} = {value!r}{(' ' + unit) if unit else ''} is not allowed: it must be finite (no NaN or inf)")


def in_range(name: str, value, lo, hi, unit: str = "", lo_open=False, hi_open=False):
    v = np.asarray(value, dtype=float)
    finite(name, value, unit)
    bad_lo = np.any(v <= lo) if lo_open else np.any(v < lo)
    bad_hi = np.any(v >= hi) if hi_open else np.any(v > hi)
    if bad_lo or bad_hi:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(
            f"{name} = {value!r}{(' ' + unit) if unit else ''} is out of range: allowed {lb}{lo}, {hi}{rb}"
        )
