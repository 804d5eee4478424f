import numpy as np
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


@pytest.fixture
def ramp_onnx():
    """ramp_onnx(path, output, mask_logit=9.0, points_scale=1.0): a tiny exported 'model'
    ("affine" | "metric") whose point map is a fixed depth ramp (1-2.3 units) times
    points_scale, with the mask logit mask_logit everywhere (9: confident)."""
    return _ramp_onnx


def _ramp_onnx(path, output: str, mask_logit: float = 9.0, points_scale: float = 1.0):
    torch = pytest.importorskip("torch", reason="exporting a test ONNX model needs torch")
    from optigeo.export import ExportConfig, export_onnx
    from optigeo.geometry import depth_to_points
    from optigeo.augment import size_for_tokens

    class _Cfg:
        name, patch_size = "ramp", 8

    _Cfg.output = output
    hin, win = size_for_tokens(96, 1.5, 8)
    kin = np.array([[win * 0.8, 0, win / 2], [0, win * 0.8, hin / 2], [0, 0, 1.0]])
    ramp = (1.0 + np.linspace(0, 1, hin)[:, None] + 0.3 * np.linspace(0, 1, win)[None, :])
    pts = torch.tensor(depth_to_points(ramp, kin), dtype=torch.float32)[None]

    class RampNet(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.config = _Cfg()
            self.register_buffer("pts", pts)

        def forward(self, image):
            return self.pts * points_scale + image.mean() * 0, torch.full((1, hin, win), mask_logit) + image.mean() * 0

    export_onnx(RampNet(), path, ExportConfig(tokens=96, aspect=1.5))
    return path
