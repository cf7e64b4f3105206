"""Near-field light distributions: illuminations as rays and as l_i on an angle grid.

An illumination lights the measured point (the origin, normal +z) from a spread of
incidence angles. As docs/method.md, 'Point sources and anisotropy' says, a point source
at (x, z), z > 0, with intensity I along its axis a and anisotropy mu >= 0 emits
I cos(psi)^mu at the angle psi from its axis; its ray arrives at theta = atan2(x, z) with irradiance

    E = I cos(psi)^mu cos(theta) / r^2,    r^2 = x^2 + z^2.

A source whose axis points away from the point (cos psi < 0) gives E = 0 unless it is
isotropic (mu = 0). The distribution l_i of illumination i on a grid theta_1 < ... <
theta_n is obtained by splitting each ray's E between the two grid angles that bracket
its theta with linear weights; a ray exactly on a grid angle goes wholly to it, and a ray
outside the grid's range is an error (`RayOffGridError`), never dropped. Rays within
`ON_GRID_TOLERANCE_DEG` of the grid's ends are taken to be on them (round-off of atan2).

Offers
------
Illuminations (frozen dataclasses, validated on construction):

- `PointSource`: one source at (x_cm, z_cm) with intensity, anisotropy and axis.
- `PointSources`: one illumination made of several point sources.
- `SourceArray`: the patent's array of ``count`` sources, ``spacing_cm`` apart, on the
  light plane perpendicular to the line from the point to the array's centre.
- `DistantSource`: an ideal distant light, one ray with E = irradiance cos(theta).
- `MeasuredDistribution`: l given directly on the grid.

Functions:

- `Rays` and `rays`: the exact per-ray form (angles in radians, irradiances).
- `distribution_on_grid`: l_i on a grid; `light_matrix`: L (m, n) for m illuminations.
- `ray_matrix`: all rays of m illuminations, theta (K,) and A (m, K), for the ray-exact
  forward model v = s A rho(theta).
- `nominal_angle_deg`: the single angle an illumination is usually idealised to.
- `illumination_from_spec` / `illumination_to_spec`: the rig JSON form (docs/http.md, 'Rigs').

Lights of hemisphere rigs (docs/method.md, Hemisphere rigs; `models.lights.hemisphere`; their
distributions on a domain come from `models.domain.light_matrix`):

- `DirectionalLight`, `PointLight` (an LED: position, axis, mu, intensity), `PointLights`
  (several LEDs lit together); `HemisphereLight` any of them.
- `HemisphereRays` and `hemisphere_rays`: their rays reaching a surface point.
- `directional_from_angles`: a directional light from azimuth and elevation.

Reference: the patent's sections 0026-0042 (5 point sources 0.17 cm apart on a light
plane 10 cm from the point).
"""

from models.lights.hemisphere import (
    HEMISPHERE_LIGHT_TYPES,
    DirectionalLight,
    HemisphereLight,
    HemisphereRays,
    PointLight,
    PointLights,
    directional_from_angles,
    hemisphere_rays,
)
from models.lights.rays import (
    Rays,
    distribution_on_grid,
    light_matrix,
    nominal_angle_deg,
    ray_matrix,
    rays,
)
from models.lights.sources import (
    ON_GRID_TOLERANCE_DEG,
    DistantSource,
    Illumination,
    MeasuredDistribution,
    PointSource,
    PointSources,
    SourceArray,
)
from models.lights.spec import illumination_from_spec, illumination_to_spec

__all__ = [
    "HEMISPHERE_LIGHT_TYPES",
    "ON_GRID_TOLERANCE_DEG",
    "DirectionalLight",
    "DistantSource",
    "HemisphereLight",
    "HemisphereRays",
    "Illumination",
    "MeasuredDistribution",
    "PointLight",
    "PointLights",
    "PointSource",
    "PointSources",
    "Rays",
    "SourceArray",
    "directional_from_angles",
    "distribution_on_grid",
    "hemisphere_rays",
    "illumination_from_spec",
    "illumination_to_spec",
    "light_matrix",
    "nominal_angle_deg",
    "ray_matrix",
    "rays",
]
