"""Import Mitsuba 3 and choose its variant.

`import_mitsuba()` imports the module (no variant set), with an ImportError naming
the pip extra when it is missing. `choose_variant()` picks `llvm_ad_rgb` when drjit's
LLVM backend runs here, else `scalar_rgb`: the system LLVM 14/15 makes drjit abort
the whole process, so the LLVM variant is probed once in a subprocess with a found
libLLVM-19 (or the user's DRJIT_LIBLLVM_PATH). `load_mitsuba(variant)` imports and
makes a variant current.
"""

from __future__ import annotations

import functools
import glob
import os
import subprocess
import sys

_LLVM_VARIANT = "llvm_ad_rgb"
_SCALAR_VARIANT = "scalar_rgb"
_LLVM_CANDIDATES = ("/usr/lib/x86_64-linux-gnu/libLLVM-19.so", "/usr/lib/llvm-19/lib/libLLVM.so",
                    "/usr/lib/x86_64-linux-gnu/libLLVM.so.19*", "/usr/lib/llvm-19/lib/libLLVM-19.so*")
PBR_HINT = "install the physically based rendering extra: pip install -e '.[pbr]'"


def import_mitsuba():
    """The `mitsuba` module (no variant set); ImportError naming the pip extra when missing."""
    try:
        import mitsuba as mi
    except ImportError as exc:
        raise ImportError(f"the Mitsuba renderer needs mitsuba and drjit ({exc}); {PBR_HINT}") from None
    return mi


def _llvm_library() -> str | None:
    """A libLLVM that drjit's LLVM backend runs with: the user's DRJIT_LIBLLVM_PATH, else LLVM 19."""
    user = os.environ.get("DRJIT_LIBLLVM_PATH")
    if user:
        return user
    for pattern in _LLVM_CANDIDATES:
        for path in sorted(glob.glob(pattern)):
            if os.path.isfile(path):
                return path
    return None


_PROBE = """
import mitsuba as mi, numpy as np
mi.set_variant("llvm_ad_rgb")
s = mi.load_dict({"type": "scene", "integrator": {"type": "path"},
                  "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 8, "height": 8}},
                  "ball": {"type": "sphere", "center": [0, 0, 4], "bsdf": {"type": "dielectric"}},
                  "sky": {"type": "constant"}})
assert np.isfinite(np.array(mi.render(s, spp=4))).all()
print("ok")
"""


@functools.cache
def choose_variant() -> str:
    """`llvm_ad_rgb` when it runs here, else `scalar_rgb`; probed once per process.

    The system LLVM 14/15 makes drjit abort the whole process, so the LLVM variant
    is tried in a subprocess with DRJIT_LIBLLVM_PATH set to a found libLLVM-19 (or
    the user's setting); on success this process gets the same setting.
    """
    import_mitsuba()
    lib = _llvm_library()
    if lib is None:
        return _SCALAR_VARIANT
    env = dict(os.environ, DRJIT_LIBLLVM_PATH=lib)
    try:
        probe = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                               timeout=300)
    except (OSError, subprocess.TimeoutExpired):
        return _SCALAR_VARIANT
    if probe.returncode != 0 or "ok" not in probe.stdout:
        return _SCALAR_VARIANT
    os.environ.setdefault("DRJIT_LIBLLVM_PATH", lib)
    return _LLVM_VARIANT


def load_mitsuba(variant: str | None = None):
    """Import mitsuba and make `variant` current (None: keep a current one, else
    `choose_variant()`). Returns the `mitsuba` module.

    Raises:
        ImportError: mitsuba is not installed (names the pip extra).
        ValueError: the variant is not one this mitsuba build offers.
    """
    mi = import_mitsuba()
    if variant is None:
        variant = mi.variant() or choose_variant()
    if variant not in mi.variants():
        raise ValueError(f"mitsuba variant {variant!r} not available; expected one of {mi.variants()}")
    if variant == _LLVM_VARIANT and choose_variant() != _LLVM_VARIANT:
        raise ValueError(f"mitsuba variant {variant!r} does not run here (needs libLLVM 19, e.g. Debian's "
                         "libllvm19, or DRJIT_LIBLLVM_PATH); use 'scalar_rgb'")
    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi
