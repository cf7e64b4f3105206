"""Reference materials from chalk to mirror: the held-out set of the prior benchmarks.

The project holds no measured BRDF data (no file in the tree or its history, and none
may be fetched: issue 18, 'Real data'); issue 18 item 5 quotes figures on "measured real
materials" that this tree cannot reproduce. This module is the stand-in it can: 24 named
materials of the kinds museums photograph, each a small family of instances (32 draws
over tight ranges, its own seed) of the reflectance model that describes it, with ranges
taken from the published behaviour of such materials: matte ones near Lambert or
Oren-Nayar, dielectrics with a Fresnel-weak lobe (f0 0.03-0.05), metals with no diffuse
term and f0 0.55-0.98, and a shiny tail whose roughness reaches 0.008-0.012 and whose
highlight peaks reach luminance factors of 1,000-2,000 at the patent rig's 45-degree view
(the tail the issue describes). Some use families or parameters the named priors never
use (Blinn-Phong, Ward lacquer layers, Cook-Torrance mirrors), so a prior is tested
against materials it was not drawn from. They are synthetic: the figures of
`benchmarks.bench_accuracy` on them are what a held-out set of this shape gives, not
measurements.

Offers
------
- `ReferenceMaterial`, `REFERENCE_MATERIALS`.
- `SHINY`: the names of the mirror-like materials (peak luminance factor above 500).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["INSTANCES", "REFERENCE_MATERIALS", "SHINY", "ReferenceMaterial"]

INSTANCES = 32
"""Instances (draws) of each reference material."""


@dataclass(frozen=True)
class ReferenceMaterial:
    """One reference material: a name, its kind and its instances' sample-set spec.

    Attributes
    ----------
    name : str
    kind : {"matte", "dielectric", "metal"}
    samples : mapping
        A random or layered sample-set spec (`models.sample_sets`), `INSTANCES` draws.
    """

    name: str
    kind: str
    samples: Mapping[str, Any]


def _one(
    name: str, kind: str, model: str, ranges: Mapping[str, Any], seed: int
) -> ReferenceMaterial:
    spec = {"model": model, "ranges": dict(ranges), "count": INSTANCES, "seed": seed}
    return ReferenceMaterial(name, kind, spec)


def _layers(name: str, kind: str, lobes: list[dict[str, Any]], seed: int) -> ReferenceMaterial:
    return ReferenceMaterial(name, kind, {"lobes": lobes, "count": INSTANCES, "seed": seed})


def _lobe(model: str, **ranges: Any) -> dict[str, Any]:
    return {"model": model, "ranges": ranges}


REFERENCE_MATERIALS: tuple[ReferenceMaterial, ...] = (
    # matte: chalk, plaster, paper, textiles, unglazed clay
    _one("chalk", "matte", "oren_nayar", {"rho_d": [0.85, 0.95], "sigma": [0.3, 0.5]}, 301),
    _one("plaster", "matte", "lambert", {"rho_d": [0.7, 0.9]}, 302),
    _layers("matte paper", "matte",
            [_lobe("lambert", rho_d=[0.6, 0.85]),
             _lobe("ward", rho_s=[0.01, 0.03], alpha=[0.25, 0.4])], 303),
    _one("dark felt", "matte", "oren_nayar", {"rho_d": [0.04, 0.15], "sigma": [0.5, 0.8]}, 304),
    _one("terracotta", "matte", "oren_nayar", {"rho_d": [0.25, 0.45], "sigma": [0.3, 0.6]}, 305),
    _layers("linen", "matte",
            [_lobe("oren_nayar", rho_d=[0.4, 0.7], sigma=[0.2, 0.4]),
             _lobe("ggx", rho_s=[0.02, 0.06], alpha=[0.3, 0.5], f0=0.04)], 306),
    # dielectrics: paint, plastic, ceramic, lacquer, stone, wax
    _one("satin paint", "dielectric", "ggx",
         {"rho_d": [0.3, 0.6], "rho_s": [0.05, 0.2], "alpha": [0.15, 0.3], "f0": 0.04}, 311),
    _one("glossy plastic", "dielectric", "blinn_phong",
         {"rho_d": [0.1, 0.5], "rho_s": [0.05, 0.2], "shininess": [200.0, 800.0]}, 312),
    _one("glazed ceramic", "dielectric", "ggx",
         {"rho_d": [0.5, 0.8], "rho_s": [0.3, 0.8], "alpha": [0.012, 0.03],
          "f0": [0.04, 0.05]}, 313),
    _layers("varnished wood", "dielectric",
            [_lobe("lambert", rho_d=[0.15, 0.35]),
             _lobe("ward", rho_s=[0.02, 0.08], alpha=[0.2, 0.35]),
             _lobe("ward", rho_s=[0.05, 0.15], alpha=[0.015, 0.04])], 314),
    _one("polished obsidian", "dielectric", "cook_torrance",
         {"rho_d": [0.0, 0.03], "rho_s": [0.5, 1.0], "m": [0.01, 0.02], "f0": [0.04, 0.05]}, 315),
    _layers("lacquer", "dielectric",
            [_lobe("lambert", rho_d=[0.05, 0.3]),
             _lobe("ggx", rho_s=[0.6, 1.0], alpha=[0.01, 0.02], f0=0.04),
             _lobe("ggx", rho_s=[0.1, 0.3], alpha=[0.2, 0.35], f0=0.04)], 316),
    _one("beeswax", "dielectric", "cook_torrance",
         {"rho_d": [0.4, 0.7], "rho_s": [0.1, 0.3], "m": [0.2, 0.35], "f0": 0.04}, 317),
    _one("marble", "dielectric", "ggx",
         {"rho_d": [0.6, 0.85], "rho_s": [0.1, 0.4], "alpha": [0.05, 0.1], "f0": 0.04}, 318),
    # metals: brushed, blasted, polished, gilt, tarnished
    _one("brushed aluminium", "metal", "ggx",
         {"rho_d": 0.0, "rho_s": [0.6, 0.9], "alpha": [0.15, 0.3], "f0": [0.9, 0.95]}, 321),
    _one("blasted steel", "metal", "cook_torrance",
         {"rho_d": 0.0, "rho_s": [0.4, 0.7], "m": [0.25, 0.4], "f0": [0.55, 0.6]}, 322),
    _one("polished brass", "metal", "ggx",
         {"rho_d": 0.0, "rho_s": [0.7, 1.0], "alpha": [0.02, 0.04], "f0": [0.7, 0.9]}, 323),
    _one("gold leaf", "metal", "ggx",
         {"rho_d": 0.0, "rho_s": [0.6, 0.9], "alpha": [0.04, 0.08], "f0": [0.8, 0.95]}, 324),
    _one("polished silver", "metal", "cook_torrance",
         {"rho_d": 0.0, "rho_s": [0.5, 0.8], "m": [0.01, 0.016], "f0": [0.95, 0.98]}, 325),
    _one("chrome", "metal", "ggx",
         {"rho_d": 0.0, "rho_s": [0.3, 0.5], "alpha": [0.008, 0.012], "f0": [0.55, 0.65]}, 326),
    _one("tarnished copper", "metal", "ward",
         {"rho_d": [0.02, 0.08], "rho_s": [0.2, 0.5], "alpha": [0.08, 0.15]}, 327),
    _one("satin nickel", "metal", "blinn_phong",
         {"rho_d": 0.0, "rho_s": [0.3, 0.6], "shininess": [30.0, 100.0]}, 328),
    _layers("patinated bronze", "metal",
            [_lobe("oren_nayar", rho_d=[0.1, 0.3], sigma=[0.3, 0.6]),
             _lobe("ggx", rho_s=[0.1, 0.3], alpha=[0.1, 0.2], f0=[0.5, 0.6])], 329),
    _one("pewter", "metal", "ggx",
         {"rho_d": 0.0, "rho_s": [0.4, 0.7], "alpha": [0.06, 0.12], "f0": [0.55, 0.65]}, 330),
)  # fmt: skip
"""The reference materials, matte to mirror."""

SHINY: frozenset[str] = frozenset(
    {"glazed ceramic", "polished obsidian", "lacquer", "polished silver", "chrome",
     "polished brass"}
)  # fmt: skip
"""The mirror-like reference materials: roughness 0.04 or less, peaks above 500."""
