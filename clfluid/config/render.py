"""Schema of a render config (``clfluid render RUN_DIR --config CONFIG.yaml``).

Axes are the volume's: x horizontal (right in the default view), y up, z depth (the
default camera looks along +z, from the z = 0 face). Lengths along a ray are in voxels
(the step) or metres (the extinction, through the frames' voxel size). Colours are
linear RGB (the OpenEXR output); the PNG is display-referred (sRGB transfer after the
exposure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from clfluid.config.loader import apply_overrides, build_dataclass, load_config, to_dict
from clfluid.config.loader import option as _f

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class ImageConfig:
    width: int = _f(512, "image width, pixels", min=1, max=16384)
    height: int = _f(512, "image height, pixels", min=1, max=16384)


@dataclass(frozen=True)
class CameraConfig:
    projection: str = _f("orthographic", "orthographic (parallel rays along the view axis) or perspective", choices=("orthographic", "perspective"))
    yaw: float = _f(0.0, "rotation of the camera about the up (y) axis around the volume centre, degrees; 0 looks along +z (from the z = 0 side) with x to the right, 90 looks along +x (from the x = 0 side)", min=-360.0, max=360.0)
    elevation: float = _f(0.0, "rotation of the camera above the horizontal plane, degrees (positive looks down on the volume)", min=-89.0, max=89.0)
    zoom: float = _f(1.0, "magnification: 1 fits the volume's projected bounding box into the image, 2 shows half of it", exclusive_min=0.0)
    fov: float = _f(30.0, "vertical field of view of the perspective camera at zoom 1, degrees", exclusive_min=0.0, max=170.0)

    READS: ClassVar[dict] = {"projection": {"orthographic": (), "perspective": ("fov",)}}


@dataclass(frozen=True)
class SmokeConfig:
    extinction: float = _f(30.0, "extinction coefficient sigma_t per unit smoke density, 1/m (optical depth = sigma_t * density * path length in metres)", min=0.0)
    albedo: float = _f(0.9, "single-scattering albedo sigma_s / sigma_t (0: black absorbing smoke)", min=0.0, max=1.0)
    density_scale: float = _f(1.0, "density multiplier applied before rendering (dimensionless)", min=0.0)


@dataclass(frozen=True)
class LightConfig:
    direction: tuple[float, float, float] = _f((-0.5, 1.0, -0.5), "direction TOWARDS the directional light, volume axes (x, y, z); normalised (default: from the upper left, in front)")
    colour: RGB = _f((1.0, 1.0, 1.0), "light colour, linear RGB", min=0.0)
    intensity: float = _f(1.2, "light intensity (multiplies colour)", min=0.0)
    anisotropy: float = _f(0.0, "Henyey-Greenstein g of the phase function (0 isotropic, > 0 forward scattering), normalised so that the isotropic phase is 1", min=-0.95, max=0.95)
    shadows: bool = _f(True, "self-shadowing: attenuate the light by the smoke between a voxel and the light (a light pass per frame)")

    def validate(self):
        if math.hypot(*self.direction) == 0.0:
            raise ValueError(("direction", f"expected a non-zero vector, got {list(self.direction)}"))


@dataclass(frozen=True)
class AmbientConfig:
    colour: RGB = _f((0.6, 0.7, 0.9), "ambient (sky) light colour, linear RGB; scattered without shadowing", min=0.0)
    intensity: float = _f(0.25, "ambient intensity (multiplies colour)", min=0.0)


@dataclass(frozen=True)
class MarchConfig:
    step: float = _f(1.0, "ray-march step of the view pass, in voxels (1: about one sample per voxel crossed; on the benchmark plume within 0.6 of 255 sRGB levels of a 1/8-voxel step, at half the cost of 0.5)", exclusive_min=0.0, max=4.0)
    min_transmittance: float = _f(1e-4, "a ray stops once its transmittance falls below this (early termination; 0 never stops)", min=0.0, max=1.0)
    skip_optical_depth: float = _f(1e-4, "empty-space skipping: blocks whose densities all give an optical depth per voxel (extinction * density * h) at or below this are skipped; a ray's transmittance changes by less than exp(-this * voxels skipped); 0: only blocks without smoke (exact)", min=0.0, max=0.1)
    block: int = _f(8, "edge of the cubic blocks, in voxels, that the view pass skips when they are empty", min=2, max=64)


@dataclass(frozen=True)
class OutputConfig:
    exposure: float = _f(0.0, "PNG exposure, stops: linear RGB is multiplied by 2**exposure before the sRGB transfer", min=-20.0, max=20.0)
    exr: bool = _f(True, "write images/frame_NNNN.exr (linear premultiplied RGBA, float32)")
    png: bool = _f(True, "write images/frame_NNNN.png (sRGB, 8 bits, straight alpha)")


@dataclass(frozen=True)
class AnimationConfig:
    gif: bool = _f(False, "write animation.gif from the rendered frames (imageio, Pillow)")
    mp4: bool = _f(False, "write animation.mp4 (H.264 through the ffmpeg binary of the imageio-ffmpeg wheel)")
    fps: float = _f(24.0, "frames per second of the animations", exclusive_min=0.0, max=240.0)


@dataclass(frozen=True)
class SceneConfig:
    obstacles: bool = _f(False, "draw the run's obstacles: the solid cells of the `obstacles` in its run.json's simulation config, as opaque boxes lit like a matte surface by the light (shadowed by the smoke) and the ambient; smoke in front of them is drawn over them and smoke behind them is hidden; they cast no shadow on the smoke. A run whose config has no obstacles (an interpolation) draws none")
    obstacle_colour: RGB = _f((0.45, 0.42, 0.38), "diffuse reflectance of the obstacles, linear RGB", min=0.0, max=1.0)
    box: bool = _f(False, "draw the 12 edges of the domain's box: the front ones over the smoke, the back ones behind it (and behind obstacles)")
    box_colour: RGB = _f((0.35, 0.35, 0.35), "colour of the box's edges, linear RGB", min=0.0)
    box_width: float = _f(1.5, "width of the box's edges, pixels", exclusive_min=0.0, max=32.0)


@dataclass(frozen=True)
class RenderConfig:
    """How density frames are turned into images; see each field's doc for units."""

    name: str = _f("render", "a label for the render")
    image: ImageConfig = _f(ImageConfig(), "image size")
    camera: CameraConfig = _f(CameraConfig(), "camera (orbits the volume centre)")
    smoke: SmokeConfig = _f(SmokeConfig(), "optical properties of the smoke")
    light: LightConfig = _f(LightConfig(), "directional light with single scattering")
    ambient: AmbientConfig = _f(AmbientConfig(), "unshadowed ambient light")
    background: tuple[float, float, float, float] = _f((0.02, 0.02, 0.03, 1.0), "background behind the smoke, linear RGBA (alpha 0: transparent)", min=0.0)
    march: MarchConfig = _f(MarchConfig(), "ray marching")
    output: OutputConfig = _f(OutputConfig(), "image files")
    animation: AnimationConfig = _f(AnimationConfig(), "animations of the rendered sequence")
    scene: SceneConfig = _f(SceneConfig(), "what is drawn besides the smoke: the run's obstacles, the domain's box")

    def validate(self):
        if self.background[3] > 1.0:
            raise ValueError(("background[3]", f"expected an alpha <= 1, got {self.background[3]}"))
        if not (self.output.exr or self.output.png):
            raise ValueError(("output", "at least one of exr, png must be true"))
        if self.animation.gif or self.animation.mp4:
            if not self.output.png:
                raise ValueError(("animation", "animations are made from the PNG images: set output.png: true"))


def load_render_config(path=None, overrides=()) -> RenderConfig:
    """Read (``path``; ``None``: the defaults), override (``--set a.b=value``) and validate."""
    if path is None:
        return build_dataclass(RenderConfig, apply_overrides({}, overrides, schema=RenderConfig), src="--set")
    return load_config(RenderConfig, path, overrides)


def render_config_from_dict(data: dict, src="<dict>") -> RenderConfig:
    return build_dataclass(RenderConfig, data, src=src)


__all__ = ["RenderConfig", "load_render_config", "render_config_from_dict", "to_dict"]
