"""Benchmarks of the project, kept out of the importable packages ``models`` and ``service``.

Run them from the clone's root (README, "Benchmarks"):

- ``python -m benchmarks.bench``: applying W to 4M float32 pixels against a memory-bound
  copy, and training; plugins ``benchmarks/bench_<name>.py`` run with ``--only <name>``.
- ``python -m benchmarks.bench_model_fit``: model_fit, us/pixel on 1M pixels on one core,
  and its RMSE against the patent's condition 2.
- ``python -m benchmarks.bench_accuracy``: RMSE on held-out materials of several families
  for each estimator, and mixture against plain Wiener throughput (issue 10, section 5).
- ``python -m benchmarks.bench_mixture_cost``: where the mixture's time goes (its weights,
  the GEMMs a fused kernel would take) against plain Wiener in one run (issue 20).
- ``python -m benchmarks.bench_realdata --diligent PATH``: DiLiGenT's ``ball`` through a
  hemisphere rig: normals' angular error beside least squares, leave-one-light-out
  relighting PSNR beside PTM and HSH (issue 18, "Real data").
- ``python -m benchmarks.bench_fieldmaps``: hemisphere speed with 49 lights on the
  3-degree domain: training, normals and albedo maps, a relit tile (issue 18, "Speed").
- ``python -m benchmarks.bench_http_ab --tree NAME=PATH``: the ``.npy`` estimate route of
  this tree against other checkouts and a raw uvicorn endpoint, alternated (issue 20).

They print figures (ratios against a baseline measured in the same process); tests check
what the figures are, never the wall time.
"""
