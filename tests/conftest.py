import pytest

import sim  # noqa: F401  (sets the MUJOCO_GL=egl default before any test module imports mujoco)


@pytest.fixture(scope="session")
def jit_variant() -> str:
    """The JIT Mitsuba variant the physically based sensors need; skips the test when
    Mitsuba is missing or only its scalar variants run here (no libLLVM 19)."""
    pytest.importorskip("mitsuba", reason="mitsuba not installed (pip install -e '.[pbr]')")
    from sim.mitsuba.scene import choose_variant

    variant = choose_variant()
    if variant.startswith("scalar"):
        pytest.skip("d435-pbr needs a JIT Mitsuba variant (llvm_ad_rgb with libLLVM 19); only scalar runs here")
    return variant


@pytest.fixture
def command_args():
    """command_args(module, argv=(), **fields): the argparse Namespace a command module's
    parser makes of `argv`, with some fields then set directly."""
    import argparse
    import importlib

    def make(module: str, argv=(), **fields) -> argparse.Namespace:
        parser = argparse.ArgumentParser()
        importlib.import_module(module).add_arguments(parser)
        args = parser.parse_args(list(argv))
        for k, v in fields.items():
            setattr(args, k, v)
        return args

    return make
