"""The numerical core of BRDF estimation: pure NumPy/SciPy, no HTTP, no files.

One module per concept:

- `models.errors`: the domain exceptions.
- `models.grid`: incidence-angle grids.
- `models.directions`: hemisphere incidence domains (direction sets with solid angles)
  and the split of a ray's irradiance over them.
- `models.reflectance`: reflectance families (Lambert, Ward, Cook-Torrance, GGX,
  Blinn-Phong, Oren-Nayar) as luminance factors, and sample-set builders.
- `models.lights`: near-field light distributions resolved onto a grid or as exact rays;
  directional lights and point LEDs of hemisphere rigs (`models.lights.hemisphere`).
- `models.domain`: a rig's incidence domain (an angle grid or hemisphere directions), its
  light and system matrices, channel gains and training samples, in one code path.
- `models.near_field`: per-pixel estimators under near LEDs.
- `models.noise`: camera noise models.
- `models.system`: the system matrix H, the forward model, calibration of s, flat-field
  normalisation, the condition number.
- `models.sample_sets`: training sets by recipe: grids, random draws, layered materials.
- `models.priors`: named priors (documented sample sets, mixture components).
- `models.estimators`: inverse, pseudo-inverse, Wiener and mixture-prior Wiener
  estimators as values, and `LinearOperator`, the one way to apply a linear one.
- `models.fitting`: the patent's conventional Ward-fitting baselines.
- `models.least_squares`: the batched bounded damped-Newton (Levenberg-Marquardt) solver.
- `models.model_fit`: model-constrained estimation at Wiener speed.
- `models.relighting`: s l_new^t rho, and its linear form for stored pixel vectors.
- `models.luma`: the grey value of RGB pixels (BT.709 weights).
- `models.rti`: RTI interchange: PTM, HSH and bilinear light bases, least-squares fits,
  8-bit planes, and PCA planes that carry a linear estimator's relighting.
- `models.simulation`: the patent's simulation; `models.simulation_report` its table,
  JSON, plots and command line (``python -m models.simulation``).

Benchmarks live outside the package, in ``benchmarks/``: throughput (``python -m
benchmarks.bench``) and accuracy on held-out materials (``python -m
benchmarks.bench_accuracy``).
"""
