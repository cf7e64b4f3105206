"""The numerical core of BRDF estimation: pure NumPy/SciPy, no HTTP, no files.

One module per concept:

- `models.errors`: the domain exceptions.
- `models.grid`: incidence-angle grids.
- `models.reflectance`: reflectance families (Lambert, Ward, Cook-Torrance, GGX,
  Blinn-Phong, Oren-Nayar) as luminance factors, and sample-set builders.
- `models.lights`: near-field light distributions resolved onto a grid or as exact rays.
- `models.noise`: camera noise models.
- `models.system`: the system matrix H, the forward model, calibration of s.
- `models.sample_sets`: training sets by recipe: grids, random draws, layered materials.
- `models.priors`: named priors (documented sample sets, mixture components).
- `models.estimators`: inverse, pseudo-inverse, Wiener and mixture-prior Wiener
  estimators as values.
- `models.fitting`: the patent's conventional Ward-fitting baselines.
- `models.least_squares`: the batched bounded damped-Newton (Levenberg-Marquardt) solver.
- `models.model_fit`: model-constrained estimation at Wiener speed.
- `models.simulation`: the patent's simulation (``python -m models.simulation``).
- `models.bench`: throughput benchmarks (``python -m models.bench``).
- `models.bench_accuracy`: accuracy on held-out materials of several families
  (``python -m models.bench_accuracy``).
"""
