"""Surface materials of the synthetic world and their optical properties.

Each material carries what the RGB renderer, the ToF model and the LiDAR need: visible
albedo, near-infrared (850 nm) diffuse reflectance, specular strength (polished floors,
glass), a procedural texture kind and whether light passes through it (glass).
Look-ups are vectorised: ``TABLE.<property>[material_ids]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distill.core.errors import InputError


@dataclass(frozen=True)
class Material:
    name: str
    albedo: tuple[float, float, float]  # linear RGB diffuse albedo
    ir_albedo: float  # diffuse reflectance at 850 nm (what the ToF and LiDAR see)
    specular: float = 0.0  # mirror-like share of reflection (0 matte .. 1 mirror)
    shininess: float = 20.0  # Blinn-Phong exponent of the highlight
    texture: str = "none"  # none | tiles | wood | fabric | paint | carpet | noise
    texture_scale: float = 0.5  # metres per texture period
    transparent: bool = False  # glass: transmits light (RGB, ToF partly, LiDAR fully)
    transmission: float = 0.0  # share of light passing through a transparent material


MATERIALS: tuple[Material, ...] = (
    Material("floor_tile_polished", (0.62, 0.60, 0.56), 0.55, specular=0.90, shininess=800,
             texture="tiles", texture_scale=0.6),
    Material("floor_stone_polished", (0.35, 0.34, 0.33), 0.47, specular=0.95, shininess=1500,
             texture="tiles", texture_scale=0.8),
    Material("floor_tile_matte", (0.55, 0.52, 0.47), 0.50, specular=0.08, texture="tiles",
             texture_scale=0.4),
    Material("floor_wood", (0.45, 0.30, 0.18), 0.45, specular=0.25, shininess=60,
             texture="wood", texture_scale=0.15),
    Material("floor_carpet", (0.30, 0.32, 0.36), 0.40, texture="carpet", texture_scale=0.05),
    Material("wall_paint_white", (0.82, 0.82, 0.80), 0.80, specular=0.03, texture="paint"),
    Material("wall_paint_beige", (0.76, 0.68, 0.55), 0.70, specular=0.03, texture="paint"),
    Material("wall_paint_grey", (0.45, 0.46, 0.48), 0.40, specular=0.03, texture="paint"),
    Material("ceiling", (0.88, 0.88, 0.88), 0.80, texture="paint"),
    Material("door_wood", (0.40, 0.26, 0.15), 0.35, specular=0.12, texture="wood",
             texture_scale=0.2),
    Material("door_dark", (0.08, 0.08, 0.09), 0.05, specular=0.10, texture="paint"),
    Material("metal_frame", (0.55, 0.56, 0.58), 0.30, specular=0.60, shininess=90),
    Material("glass_clear", (0.90, 0.95, 0.95), 0.02, specular=0.90, shininess=2000,
             transparent=True, transmission=0.85),
    Material("glass_tinted", (0.55, 0.70, 0.70), 0.02, specular=0.90, shininess=2000,
             transparent=True, transmission=0.55),
    Material("furniture_wood", (0.50, 0.35, 0.20), 0.45, specular=0.15, texture="wood",
             texture_scale=0.25),
    Material("furniture_fabric", (0.25, 0.30, 0.45), 0.35, texture="fabric",
             texture_scale=0.03),
    Material("furniture_fabric_dark", (0.06, 0.06, 0.07), 0.04, texture="fabric",
             texture_scale=0.03),
    Material("furniture_white", (0.85, 0.85, 0.83), 0.80, specular=0.10),
    Material("furniture_metal", (0.40, 0.41, 0.43), 0.25, specular=0.50, shininess=60),
    Material("clothes_light", (0.70, 0.60, 0.50), 0.60, texture="fabric", texture_scale=0.04),
    Material("clothes_dark", (0.07, 0.07, 0.09), 0.06, texture="fabric", texture_scale=0.04),
    Material("clothes_colour", (0.55, 0.15, 0.12), 0.45, texture="fabric", texture_scale=0.04),
    Material("skin", (0.72, 0.52, 0.42), 0.45, specular=0.05),
    Material("clutter_cardboard", (0.55, 0.42, 0.28), 0.50, texture="noise"),
    Material("clutter_plastic", (0.15, 0.35, 0.60), 0.30, specular=0.30, shininess=40),
    Material("plant", (0.12, 0.35, 0.10), 0.55, texture="noise", texture_scale=0.05),
)

MATERIAL_ID: dict[str, int] = {m.name: i for i, m in enumerate(MATERIALS)}


class MaterialTable:
    """Column arrays over :data:`MATERIALS`, indexed by material id."""

    def __init__(self, materials: tuple[Material, ...] = MATERIALS):
        self.materials = materials
        self.albedo = np.array([m.albedo for m in materials], np.float32)
        self.ir_albedo = np.array([m.ir_albedo for m in materials], np.float32)
        self.specular = np.array([m.specular for m in materials], np.float32)
        self.shininess = np.array([m.shininess for m in materials], np.float32)
        self.transparent = np.array([m.transparent for m in materials], bool)
        self.transmission = np.array([m.transmission for m in materials], np.float32)
        self.texture_scale = np.array([m.texture_scale for m in materials], np.float32)
        kinds = sorted({m.texture for m in materials})
        self.texture_kinds = kinds
        self.texture = np.array([kinds.index(m.texture) for m in materials], np.int16)

    def id(self, name: str) -> int:
        if name not in MATERIAL_ID:
            raise InputError(f"unknown material {name!r}; known: {sorted(MATERIAL_ID)}")
        return MATERIAL_ID[name]


TABLE = MaterialTable()
