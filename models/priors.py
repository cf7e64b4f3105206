"""Named priors: a small library of documented sample sets a user can name.

A prior is one or more components, each a sample set (`models.sample_sets`); method
``wiener_mixture`` makes one Gaussian of each component, the other methods pool them into
one set. Every definition is a JSON sample-set spec, so ``GET /v1/priors`` can show it.
The draws are quasi-random (scrambled Sobol, fixed seeds): a name always means the same
BRDFs, and an estimator stored under a name keeps its meaning, so a prior's samples are
never changed: a new version gets a new name. Ranges are the valid ranges of
`models.reflectance` restricted to what the materials named show. The first priors'
roughness starts at 0.03-0.05 because a sharper lobe falls between the rig's
illuminations and only blurs a prior of resolvable materials.

Polished metals, glazed ceramic and lacquer are sharper than any rig resolves (roughness
near 0.01, highlight peaks of luminance factors in the thousands). ``polished`` covers
them with GGX lobes whose roughness is drawn log-uniformly down to 0.008 (a uniform range
would leave that end almost empty): a rig sees only the energy of such a lobe in the
illumination that catches it, and a prior of sharp lobes of every width teaches the
estimator to return a lobe of that energy, broadened to what the rig resolves, where a
prior of broad lobes explains the same pixel with a broad lobe of the wrong energy
(1.4-1.9 times too much on the mirror-like materials of `benchmarks.bench_accuracy`).
``common-materials-2`` is ``common-materials`` plus ``polished``'s components: the default
for ``wiener_mixture`` when the material is not known (issue 18, item 5). Its shiny
components hold 16 draws each (`_SHINY_COUNT`: the mixture's pooled relative noise).
Plain ``wiener`` pools it into one Gaussian that the shiny draws dominate, which costs
matte materials several times their error; use the mixture, or ``common-materials`` when
nothing shiny is expected.

Offers
------
- `Prior`: a named prior (name, one-line description, labelled components).
- `PRIORS`: the priors by name: ``ward-patent``, ``dielectrics``, ``metals``, ``matte``,
  ``layered``, ``common-materials`` (all components of the others), ``polished`` and
  ``common-materials-2`` (``common-materials`` and ``polished``).
- `DEFAULT_PRIOR`: the name of the default prior, ``common-materials-2``.
- `get_prior(name)`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from models.errors import UnknownNameError
from models.sample_sets import SampleSet, sample_set
from models.simulation import SimulationConfig

__all__ = ["DEFAULT_PRIOR", "PRIORS", "Prior", "get_prior"]

_COUNT = 1024
"""Draws per random component: a power of two (Sobol's balance), and in n = 90 angles
enough for a covariance whose smallest eigenvalues the rig can see to settle."""


@dataclass(frozen=True, eq=False)
class Prior:
    """A named prior.

    Attributes
    ----------
    name : str
        Its name (a key of `PRIORS`).
    description : str
        One line: the materials it is meant for.
    specs : tuple of (str, mapping)
        The components' labels and sample-set specs.

    Examples
    --------
    >>> p = Prior("glossy-ward", "Glossy Ward surfaces.", (("ward", {"model": "ward",
    ...           "parameters": {"rho_d": [0.1], "rho_s": [0.5, 0.9], "alpha": [0.1]}}),))
    >>> p.count, p.to_spec()["components"][0]["label"]
    (2, 'ward')
    """

    name: str
    description: str
    specs: tuple[tuple[str, Mapping[str, Any]], ...]
    components: tuple[tuple[str, SampleSet], ...] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "components", tuple((label, sample_set(spec)) for label, spec in self.specs)
        )

    @property
    def count(self) -> int:
        """int: the number of BRDFs over all components."""
        return sum(s.count for _, s in self.components)

    def to_spec(self) -> dict[str, Any]:
        """JSON form: name, description, and each component's label and canonical spec."""
        return {
            "name": self.name,
            "description": self.description,
            "sample_count": self.count,
            "components": [
                {"label": label, "samples": s.to_spec()} for label, s in self.components
            ],
        }


_WARD_PATENT = (
    "ward-patent",
    {
        "model": "ward",
        "parameters": {k: list(v) for k, v in SimulationConfig().training_parameters.items()},
    },
)
_DIELECTRIC_GGX = (
    "dielectric-ggx",
    {
        "model": "ggx",
        "ranges": {"rho_d": [0.0, 0.9], "rho_s": [0.05, 1.0], "alpha": [0.05, 0.5],
                   "f0": [0.02, 0.1]},
        "count": _COUNT,
        "seed": 11,
    },
)  # fmt: skip
_DIELECTRIC_CT = (
    "dielectric-cook-torrance",
    {
        "model": "cook_torrance",
        "ranges": {"rho_d": [0.0, 0.9], "rho_s": [0.05, 1.0], "m": [0.05, 0.5], "f0": [0.02, 0.1]},
        "count": _COUNT,
        "seed": 16,
    },
)
_METAL = (
    "metal",
    {
        "model": "ggx",
        "ranges": {"rho_d": 0.0, "rho_s": [0.2, 1.0], "alpha": [0.08, 0.5], "f0": [0.5, 1.0]},
        "count": _COUNT,
        "seed": 12,
    },
)
_LAMBERT = (
    "lambert",
    {"model": "lambert", "ranges": {"rho_d": [0.01, 1.0]}, "count": 256, "seed": 13},
)
_ROUGH_DIFFUSE = (
    "rough-diffuse",
    {
        "lobes": [
            {"model": "oren_nayar", "ranges": {"rho_d": [0.02, 0.95], "sigma": [0.05, 0.8]}},
            {"model": "ward", "ranges": {"rho_s": [0.0, 0.06], "alpha": [0.15, 0.5]}},
        ],
        "count": _COUNT,
        "seed": 14,
    },
)
_TWO_LOBE = (
    "two-lobe",
    {
        "lobes": [
            {"model": "lambert", "ranges": {"rho_d": [0.0, 0.6]}},
            {"model": "ward", "ranges": {"rho_s": [0.05, 0.5], "alpha": [0.2, 0.45]}},
            {"model": "ward", "ranges": {"rho_s": [0.05, 0.5], "alpha": [0.06, 0.15]}},
        ],
        "count": _COUNT,
        "seed": 15,
    },
)

_SHINY_COUNT = 16
"""Draws per shiny component. A mixture's relative noise is taken from the pooled samples
(docs/method.md, 'The mixture prior'), whose mean square a mirror draw (pixel values in
the hundreds) dominates: with 256 draws each the mirror illumination's assumed noise grew
8.6 times and the middle materials of `benchmarks.bench_accuracy` lost 2-4 times in RMSE;
with 16 (0.6 % of the prior) they stay within 1.3 times of ``common-materials`` and the
tail keeps its gain. A sharp GGX lobe has 4 parameters, so 16 quasi-random draws span its
component."""

_MIRROR_METAL = (
    "mirror-metal",
    {
        "model": "ggx",
        "ranges": {"rho_d": 0.0, "rho_s": [0.2, 1.0], "alpha": {"log": [0.008, 0.035]},
                   "f0": [0.5, 1.0]},
        "count": _SHINY_COUNT,
        "seed": 21,
    },
)  # fmt: skip
_POLISHED_METAL = (
    "polished-metal",
    {
        "model": "ggx",
        "ranges": {"rho_d": 0.0, "rho_s": [0.2, 1.0], "alpha": {"log": [0.03, 0.1]},
                   "f0": [0.5, 1.0]},
        "count": _SHINY_COUNT,
        "seed": 23,
    },
)  # fmt: skip
_GLOSSY_COAT = (
    "glossy-coat",
    {
        "lobes": [
            {"model": "lambert", "ranges": {"rho_d": [0.0, 0.9]}},
            {"model": "ggx", "ranges": {"rho_s": [0.05, 1.0], "alpha": {"log": [0.008, 0.06]},
                                        "f0": [0.02, 0.1]}},
        ],
        "count": _SHINY_COUNT,
        "seed": 22,
    },
)  # fmt: skip

PRIORS: dict[str, Prior] = {
    p.name: p
    for p in (
        Prior(
            "ward-patent",
            "Ward surfaces of the patent's simulation: its 1900-BRDF training grid.",
            (_WARD_PATENT,),
        ),
        Prior(
            "dielectrics",
            "Plastics, paint, varnish, glazed ceramics: diffuse plus a Fresnel-weak "
            "microfacet lobe (GGX or Cook-Torrance, f0 0.02-0.1).",
            (_DIELECTRIC_GGX, _DIELECTRIC_CT),
        ),
        Prior(
            "metals",
            "Bare and polished metals, gilding: no diffuse term, a strong GGX lobe (f0 0.5-1).",
            (_METAL,),
        ),
        Prior(
            "matte",
            "Paper, plaster, textiles, unglazed clay: Lambertian, and rough (Oren-Nayar) "
            "diffuse with a weak sheen.",
            (_LAMBERT, _ROUGH_DIFFUSE),
        ),
        Prior(
            "layered",
            "Coated and two-layer materials (lacquer over wood or paint): diffuse base, a "
            "broad and a sharp Ward lobe.",
            (_TWO_LOBE,),
        ),
        Prior(
            "common-materials",
            "All of the above as mixture components (the default before common-materials-2).",
            (
                _WARD_PATENT,
                _DIELECTRIC_GGX,
                _DIELECTRIC_CT,
                _METAL,
                _LAMBERT,
                _ROUGH_DIFFUSE,
                _TWO_LOBE,
            ),
        ),
        Prior(
            "polished",
            "Polished metals, glazed ceramic, lacquer and polished stone: mirror-like GGX "
            "lobes, roughness log-uniform 0.008-0.1.",
            (_MIRROR_METAL, _POLISHED_METAL, _GLOSSY_COAT),
        ),
        Prior(
            "common-materials-2",
            "common-materials and polished as mixture components, chalk to mirror: the "
            "default when the material is not known.",
            (
                _WARD_PATENT,
                _DIELECTRIC_GGX,
                _DIELECTRIC_CT,
                _METAL,
                _LAMBERT,
                _ROUGH_DIFFUSE,
                _TWO_LOBE,
                _MIRROR_METAL,
                _POLISHED_METAL,
                _GLOSSY_COAT,
            ),
        ),
    )
}
"""The named priors."""

DEFAULT_PRIOR = "common-materials-2"
"""The prior for a material not known in advance (with ``wiener_mixture``)."""


def get_prior(name: str) -> Prior:
    """The prior called `name`.

    Raises
    ------
    UnknownNameError
        No prior has that name.

    Examples
    --------
    >>> prior = get_prior("common-materials")
    >>> len(prior.components), prior.components[0][0]
    (7, 'ward-patent')
    """
    prior = PRIORS.get(name) if isinstance(name, str) else None
    if prior is None:
        raise UnknownNameError(f"unknown prior {name!r}; expected one of {', '.join(PRIORS)}")
    return prior
