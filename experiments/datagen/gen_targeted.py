"""The paper's transparency-targeted rendering set (suppl. "Targeted Data Generation
Details", Table tab:rendering_details): clean synthetic depth of glassware and
optical regions, in the frame format.

Subsets:
    object   object-centric optical: a dining-room table with 3-6 cups and 3-6 wine
             glasses (glass only, >= 0.12 m apart, a focus light), 8 orbit views at
             1.2-2.0 m (worlds.tabletop.OBJECT_CENTRIC, worlds.orbit); views with
             too little glassware in frame are replaced, so every scene has 8.
    general  general-scene: random indoor floors with glass doors, partitions and
             mirrors (worlds.indoor), 8 views aimed at glass or mirrors.
Both use the paper's camera: a focal length of 23.44-32.11 mm per view on a
24 x 18 mm sensor, fitted to a 4:3 image.

Layout of `out`:
    gen_config.json, dataset.json, index.txt
    <subset>/s<scene:06d>/v<view>/       one frame folder per view (optigeo.frames)
    <subset>/s<scene:06d>/scene.json     the scene's world seed, views and filter
                                         counts; written last, it marks the scene done
Everything about scene s depends on (seed, subset, s) only, so a rerun skips
finished frames and scenes and gives the same files as an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from experiments.datagen.render_frame import RENDERERS, check_renderer
from experiments.io import MARKER, check_same_config, claim_output_dir, clean_partial, create_output_dir
from optigeo.atomic import atomic_write_json
from optigeo.frames import write_index

Subset = Literal["object", "general"]
SUBSETS: tuple[Subset, ...] = ("object", "general")
CHOICES = {"object": ("object",), "general": ("general",), "both": SUBSETS}
# Table tab:rendering_details columns.
TABLE = {"object": ("Tabletop glassware", "Clean transparent-object geometry"),
         "general": ("Indoor layouts", "Scene-level geometric diversity")}
WORLD_ATTEMPTS = 10  # world seeds tried per scene before giving up
ATTEMPT_STRIDE = 10_000_000  # seed offset of each retry; > the largest scene count


@dataclass(frozen=True)
class TargetedConfig:
    """What `optigeo gen-targeted` renders.

    subset: "object", "general" or "both".
    scenes: scenes per subset.
    views: views per scene (the paper: 8).
    width, height: image size in pixels, 4:3 like the 24 x 18 mm sensor.
    spp: path-tracer samples per pixel (mitsuba only).
    seed: base seed; scene s uses world seed `seed + s`.
    renderer: "mitsuba" (path traced) or "mujoco" (raster, for quick checks).
    """

    subset: str = "object"
    scenes: int = 10
    views: int = 8
    width: int = 512
    height: int = 384
    spp: int = 16
    seed: int = 2_000_000
    renderer: str = "mitsuba"

    def __post_init__(self):
        from sim.camera import CameraSpec

        if self.subset not in CHOICES:
            raise ValueError(f"subset={self.subset!r}: expected one of {sorted(CHOICES)}")
        if self.renderer not in RENDERERS:
            raise ValueError(f"renderer={self.renderer!r}: expected one of {sorted(RENDERERS)}")
        for name, value, lo, hi in (("scenes", self.scenes, 1, ATTEMPT_STRIDE - 1), ("views", self.views, 1, 64),
                                    ("spp", self.spp, 1, 4096), ("seed", self.seed, 0, 2**31 - 1)):
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"{name}={value!r} out of range: expected an integer in {lo}..{hi}")
        if 3 * self.width != 4 * self.height:
            raise ValueError(f"size {self.width}x{self.height} is not 4:3 (the 24 x 18 mm sensor); "
                             "use e.g. 64x48, 512x384, 960x720")
        CameraSpec(self.width, self.height)  # the size limits

    @property
    def subsets(self) -> tuple[Subset, ...]:
        return CHOICES[self.subset]


def scene_dir(subset: str, scene: int) -> str:
    return f"{subset}/s{scene:06d}"


def frame_name(subset: str, scene: int, view: int) -> str:
    """A frame's folder, relative to the dataset root (the index.txt line)."""
    return f"{scene_dir(subset, scene)}/v{view}"


def view_seed(cfg: TargetedConfig, subset: str, scene: int, view: int) -> int:
    """The renderer's sample seed of one view (independent of every other view)."""
    seq = np.random.SeedSequence([cfg.seed, SUBSETS.index(subset), scene, view])
    return int(seq.generate_state(1)[0] >> 1)


def _object_world(cfg: TargetedConfig, seed: int, scene: int):
    from worlds.tabletop import OBJECT_CENTRIC, tabletop_scene

    orbit = dataclasses.replace(OBJECT_CENTRIC.orbit, n_views=cfg.views)
    world = tabletop_scene(seed, dataclasses.replace(OBJECT_CENTRIC, orbit=orbit))
    return world, world.params["layout"]["views"]


def _general_world(cfg: TargetedConfig, seed: int, scene: int):
    from worlds.indoor import IndoorConfig, indoor_scene
    from worlds.orbit import OrbitConfig

    world = indoor_scene(seed, IndoorConfig(n_views=max(4, cfg.views)))
    if len(world.views) < cfg.views:
        raise ValueError(f"only {len(world.views)} views")
    rng = np.random.default_rng([cfg.seed, SUBSETS.index("general"), scene])
    views = [{"focal_mm": float(rng.uniform(*OrbitConfig().focal_mm))} for _ in range(cfg.views)]
    return dataclasses.replace(world, views=world.views[:cfg.views]), views


# subset -> (cfg, world seed, scene) -> (world, per-view dicts with focal_mm);
# ValueError when that world cannot give cfg.views good views
WORLD_BUILDERS = {"object": _object_world, "general": _general_world}


def build_scene(cfg: TargetedConfig, subset: str, scene: int):
    """The world of one scene, its views' parameters (focal_mm, ...) and the attempts used.

    World seed `seed + scene`; when that world cannot give `cfg.views` passing
    views, `seed + scene + k * ATTEMPT_STRIDE` for k = 1, 2, ...
    """
    errors = []
    for attempt in range(WORLD_ATTEMPTS):
        try:
            world, views = WORLD_BUILDERS[subset](cfg, cfg.seed + scene + attempt * ATTEMPT_STRIDE, scene)
        except ValueError as exc:
            errors.append(str(exc))
            continue
        return world, views, attempt + 1
    raise RuntimeError(f"{subset} scene {scene}: no usable world in {WORLD_ATTEMPTS} seeds: {errors}")


def _spp(cfg: TargetedConfig) -> int | None:
    return cfg.spp if cfg.renderer == "mitsuba" else None


def make_renderer(cfg: TargetedConfig, model, camera, seed: int):
    """A renderer of `cfg.renderer` for one view (its own intrinsics and seed)."""
    return RENDERERS[cfg.renderer](model, camera, _spp(cfg), seed)[0]


ROOT_FILES = ("gen_config.json", "index.txt", "dataset.json")
COMMAND = "gen-targeted"


def render_scene(cfg: TargetedConfig, out: Path, subset: str, scene: int, bar=None) -> dict:
    """Render (or finish) one scene's frames and write its scene.json; return it."""
    import mujoco

    from optigeo.frames import write_frame
    from sim.camera import CameraSpec
    from worlds.orbit import focal_px, fovy_deg

    world, views, attempts = build_scene(cfg, subset, scene)
    folder = out / scene_dir(subset, scene)
    clean_partial(folder)
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    records = []
    for v, (T, params) in enumerate(zip(world.views, views)):
        name = frame_name(subset, scene, v)
        f_mm = params["focal_mm"]
        records.append({"frame": name, **params, "focal_px": focal_px(f_mm, cfg.width, cfg.height)})
        if (out / name).is_dir():
            continue
        seed = view_seed(cfg, subset, scene, v)
        renderer = make_renderer(cfg, world.model, CameraSpec(cfg.width, cfg.height,
                                                              fovy_deg(f_mm, cfg.width, cfg.height)), seed)
        try:
            frame = renderer.render(data, T)
        finally:
            renderer.close()
        meta = {"world": world.name, "seed": world.seed, "renderer": cfg.renderer, "sensor": None,
                "label_type": "synthetic", "generator": "optigeo gen-targeted", "subset": subset,
                "scene": scene, "view": v, "view_params": records[-1], "render_seed": seed,
                "spp": _spp(cfg),
                "glass_fraction": float(frame.mask("transparent").mean())}
        write_frame(out / name, frame.rgb, frame.depth, frame.K, meta, masks=frame.masks(),
                    world_xml=world.xml, T_world_cam=frame.T_world_cam)
        if bar is not None:
            bar.update()
    tries = [p.get("tries", 1) for p in views]
    info = {"subset": subset, "scene": scene, "world": world.name, "world_seed": world.seed,
            "world_attempts": attempts, "views": records, "view_candidates": int(sum(tries)),
            "views_rejected": int(sum(tries) - len(tries))}
    atomic_write_json(folder / "scene.json", info)
    return info


def _scene_done(out: Path, subset: str, scene: int) -> dict | None:
    path = out / scene_dir(subset, scene) / "scene.json"
    if not path.is_file():
        return None
    info = json.loads(path.read_text())
    return info if all((out / r["frame"]).is_dir() for r in info["views"]) else None


def _is_old_set(path: Path) -> bool:
    """An unmarked folder holding only a targeted set's own entries (made before markers)."""
    own = set(ROOT_FILES) | set(SUBSETS)
    return (path / "gen_config.json").is_file() and all(
        e in own or (e.startswith(".") and ".tmp" in e) for e in os.listdir(path))


def generate_targeted(cfg: TargetedConfig, out: str | Path, progress: bool = True) -> dict:
    """Render (or finish) the targeted set in `out`; return its dataset.json content.

    `out` must be new, empty, or a targeted set of the same config (it is then finished).

    Raises:
        ValueError: `out` holds a set made with another config or is not gen-targeted's
            (experiments.io), or the renderer is missing.
        PermissionError / NotADirectoryError: `out` cannot be written.
    """
    from tqdm import tqdm

    out = claim_output_dir(out, COMMAND, resume=True, adopt=_is_old_set)
    check_renderer(cfg.renderer, _spp(cfg))
    config_path = out / "gen_config.json"
    check_same_config(config_path, asdict(cfg), "a targeted set")
    create_output_dir(out, COMMAND)
    clean_partial(out, ROOT_FILES + (MARKER,))
    atomic_write_json(config_path, asdict(cfg))
    bar = tqdm(total=len(cfg.subsets) * cfg.scenes * cfg.views, desc="views", unit="view", disable=not progress)
    scenes: dict[str, list[dict]] = {}
    for subset in cfg.subsets:
        scenes[subset] = []
        for s in range(cfg.scenes):
            bar.set_postfix_str(f"{subset} {s}")
            info = _scene_done(out, subset, s)
            if info is None:
                done = sum((out / frame_name(subset, s, v)).is_dir() for v in range(cfg.views))
                bar.update(done)
                info = render_scene(cfg, out, subset, s, bar)
            else:
                bar.update(len(info["views"]))
            scenes[subset].append(info)
    bar.close()
    return _finish(cfg, out, scenes)


def _finish(cfg: TargetedConfig, out: Path, scenes: dict[str, list[dict]]) -> dict:
    """index.txt and dataset.json, counted from the scene records."""
    names = [r["frame"] for subset in cfg.subsets for info in scenes[subset] for r in info["views"]]
    write_index(out, names)
    subsets = {}
    for subset in cfg.subsets:
        infos = scenes[subset]
        content, purpose = TABLE[subset]
        subsets[subset] = {"scenes": len(infos), "images": sum(len(i["views"]) for i in infos),
                           "main_content": content, "purpose": purpose,
                           "view_candidates": sum(i["view_candidates"] for i in infos),
                           "views_rejected": sum(i["views_rejected"] for i in infos),
                           "world_retries": sum(i["world_attempts"] - 1 for i in infos)}
    total = {"scenes": sum(s["scenes"] for s in subsets.values()),
             "images": sum(s["images"] for s in subsets.values()),
             "main_content": "--", "purpose": "Targeted optical geometry supervision"}
    info = {"generator": "optigeo gen-targeted", "config": asdict(cfg), "subsets": subsets, "total": total,
            "frames": len(names)}
    atomic_write_json(out / "dataset.json", info)
    return info
