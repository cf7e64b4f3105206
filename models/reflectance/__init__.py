"""Reflectance families in the incidence plane, as luminance factors.

Every family returns the luminance factor ``rho = pi * f_r`` (reflectance relative to a
perfect diffuser, so a perfect diffuser has ``rho = 1``) of an isotropic surface, in the
incidence plane x-z (docs/method.md, 'Incidence plane and signs'): the normal is +z, a
direction is a signed angle from +z (positive towards +x), the camera looks from the angle
``-view`` and ``theta`` is the signed angle of the direction towards the light. The mirror
direction is therefore ``theta = +view``, and ``theta < 0`` lies on the camera's side.

In this plane the half vector of the light and camera directions lies at the angle
``delta = (theta - view) / 2`` from the normal, and the light and the camera both make
the angle ``beta = (theta + view) / 2`` with it (``cos beta = L.h = V.h``).

The package, one module per concept: `models.reflectance.family` (`Parameter`,
`ReflectanceFamily`), `models.reflectance.lobes` (`Lobe`), `models.reflectance.families`
(the families, `get_family`), `models.reflectance.samples` (`parameter_combinations`,
`sample_brdfs`), `models.reflectance.geometry` (`DirectionGeometry`: the angles of 3-D
rays) and `models.reflectance.hemisphere` (reflectance fields, Ward's RTI maps):

- `Parameter`: one named model parameter with its valid range.
- `ReflectanceFamily`: a family of reflectance models: its parameters, `validate`,
  `evaluate`, and for the two-term families its `Lobe`.
- `Lobe`: the specular lobe ``g`` of a family of the form ``rho = rho_d + rho_s g``,
  written once with its analytic first and second derivatives in the lobe coordinates
  (``log`` of a lobe width): the families evaluate through it, and `models.model_fit`
  fits with it.
- The families (formulas and references in their evaluators' docstrings):

  - `LAMBERT` (``rho_d``): ``rho = rho_d``.
  - `WARD` (``rho_d, rho_s, alpha``), isotropic Ward [1]_, the patent's model:
    ``rho = rho_d + rho_s exp(-tan^2 delta / alpha^2) / (4 alpha^2 sqrt(cos theta cos view))``.
  - `COOK_TORRANCE` (``rho_d, rho_s, m, f0``): Cook-Torrance [2]_ with the Beckmann
    distribution, Schlick's Fresnel approximation [3]_ and the Torrance-Sparrow geometric
    attenuation, in the normalised microfacet form of Walter et al. [4]_.
  - `GGX` (``rho_d, rho_s, alpha, f0``): the Trowbridge-Reitz (GGX) distribution [8]_
    [4]_ with the height-correlated Smith shadowing-masking function [9]_ and Schlick's
    Fresnel approximation [3]_, the microfacet model of today's renderers.
  - `BLINN_PHONG` (``rho_d, rho_s, shininess``): Blinn-Phong [5]_ with the
    ``(n + 8) / (8 pi)`` normalisation [6]_.
  - `OREN_NAYAR` (``rho_d, sigma``): the qualitative Oren-Nayar model [7]_.

- `FAMILIES`: the families by name; `get_family(name)`.
- `parameter_combinations`: all combinations of per-parameter value lists (the patent's
  "all combinations of the table").
- `sample_brdfs`: those combinations evaluated on an angle grid, one BRDF per row.
- On the hemisphere (issue 18): every family evaluates
  ``rho(w; c, n)`` for a light direction ``w``, a camera direction ``c`` and a surface
  normal ``n`` (`ReflectanceFamily.evaluate_directions`), the same formula written in
  the rays' angles (`DirectionGeometry`, `direction_geometry`, `unit_vectors`);
  `reflectance_field` gives ``f(w) = rho max(0, n . w)``, `sample_fields` the fields of
  materials times normals on a set of directions (`hemisphere_directions`), and
  `ward_to_rti` / `ward_from_rti` map Ward's ``rho_d, rho_s, alpha`` to the ``kd, ks,
  gloss`` maps of RTI viewers.

Every family here is reciprocal in this parametrisation: being isotropic (symmetric
under the mirror x -> -x) and reciprocal (symmetric under exchanging the light and the
camera), each satisfies ``rho(theta, view) = rho(view, theta)``.

References
----------
.. [1] G. J. Ward, "Measuring and modeling anisotropic reflection", SIGGRAPH '92,
   Computer Graphics 26(2), 265-272, 1992 (eq. 5a, isotropic Gaussian).
.. [2] R. L. Cook and K. E. Torrance, "A reflectance model for computer graphics",
   ACM Transactions on Graphics 1(1), 7-24, 1982.
.. [3] C. Schlick, "An inexpensive BRDF model for physically-based rendering",
   Computer Graphics Forum 13(3), 233-246, 1994.
.. [4] B. Walter, S. R. Marschner, H. Li and K. E. Torrance, "Microfacet models for
   refraction through rough surfaces", EGSR 2007 (eqs. 20, 25).
.. [5] J. F. Blinn, "Models of light reflection for computer synthesized pictures",
   SIGGRAPH '77, Computer Graphics 11(2), 192-198, 1977.
.. [6] T. Akenine-Moller, E. Haines and N. Hoffman, Real-Time Rendering, 3rd ed.,
   section 7.6 (eq. 7.49), 2008.
.. [7] M. Oren and S. K. Nayar, "Generalization of Lambert's reflectance model",
   SIGGRAPH '94, 239-246, 1994 (eq. 30, the qualitative model).
.. [8] T. S. Trowbridge and K. P. Reitz, "Average irregularity representation of a
   rough surface for ray reflection", JOSA 65(5), 531-536, 1975.
.. [9] E. Heitz, "Understanding the masking-shadowing function in microfacet-based
   BRDFs", Journal of Computer Graphics Techniques 3(2), 48-107, 2014 (eq. 99, the
   height-correlated form).
"""

from models.reflectance.families import (
    BLINN_PHONG,
    COOK_TORRANCE,
    FAMILIES,
    GGX,
    LAMBERT,
    OREN_NAYAR,
    WARD,
    get_family,
)
from models.reflectance.family import Parameter, ReflectanceFamily
from models.reflectance.geometry import DirectionGeometry, direction_geometry, unit_vectors
from models.reflectance.hemisphere import (
    OPENLIME_ALPHA_LIMITS,
    hemisphere_directions,
    reflectance_field,
    sample_fields,
    ward_from_rti,
    ward_to_rti,
)
from models.reflectance.lobes import Lobe
from models.reflectance.samples import parameter_combinations, sample_brdfs

__all__ = [
    "BLINN_PHONG",
    "COOK_TORRANCE",
    "FAMILIES",
    "GGX",
    "LAMBERT",
    "OPENLIME_ALPHA_LIMITS",
    "OREN_NAYAR",
    "WARD",
    "DirectionGeometry",
    "Lobe",
    "Parameter",
    "ReflectanceFamily",
    "direction_geometry",
    "get_family",
    "hemisphere_directions",
    "parameter_combinations",
    "reflectance_field",
    "sample_brdfs",
    "sample_fields",
    "unit_vectors",
    "ward_from_rti",
    "ward_to_rti",
]
