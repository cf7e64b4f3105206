"""Model-constrained estimation: fitting-grade accuracy at Wiener speed.

Table 6 (docs/method.md, 'Simulation and Table 6') trades accuracy for speed: fitting the Ward
model with the light distribution modelled (condition 2) is accurate but slow, Wiener
estimation is fast but a linear estimator cannot follow the curved family of real
BRDFs. This module fits every pixel's reflectance-model parameters to its pixel vector
with the full ray-exact physics of condition 2, for all pixels at once.

The forward model of illumination i with rays k (angles theta_ik, irradiances E_ik) is

    v_i = s * sum_k rho(theta_ik; p) E_ik.

Every supported family has the form rho(theta) = c_d + c_s * g(theta; q): two amplitudes
(c_d, c_s), linear in v, and one or more shape parameters q. Training precomputes per rig

- the exact rays of every illumination as the rig's ray matrix A (m, K) of
  `models.lights.ray_matrix` (A[i, k] = E_k for the rays k of illumination i), and the
  diffuse response a = s A 1;
- a table over the shape parameters q_j (the range of the parameter grid, densely and
  log-spaced for scale parameters) of the unit-lobe pixel vectors b_j = s A g(theta; q_j).

Estimation then, per block of pixels (memory stays bounded, work arrays stay in cache):

1. Seeds by variable projection over the table: for every table entry the two amplitudes
   are solved in closed form under their bounds, and each pixel starts from the entry of
   least residual, with its amplitudes solved exactly for that entry (and, with one
   shape parameter, refined to the minimum of the parabola through its neighbours). This
   is a global search over the shape parameters, so multi-modal residual landscapes
   (sharp lobes between illuminations) do not trap the fit; a pixel whose residual has a
   second valley of similar depth is also fitted from there and the better fit wins.
2. Batched damped Newton (`models.least_squares.damped_newton`: Levenberg-Marquardt with
   the exact Hessian) on all parameters jointly, with the analytic first and second
   derivatives of the ray-exact forward model, built from the family's lobe and its
   derivatives (`models.reflectance.Lobe`, the formula the family evaluates with).
   Scale parameters (Ward's alpha, Cook-Torrance's m, GGX's alpha) are fitted in log
   coordinates; bounds are held by an active set and projection. There is no Python
   loop per pixel; the few pixels that need many iterations are finished together
   after a first, blocked pass.

The residual is weighted like condition 2's (`models.fitting`): relative residuals
(maximum likelihood under the patent's relative camera noise) by default, plain ones
under additive noise. A pixel is flagged (``converged`` False) when the fit does not
converge, when its residual is inconsistent with the model at the noise level (for
example a saturated, clipped vector), or when it reaches a given saturation level; a
pixel without signal (every value <= 0) cannot be fitted and gets NaN parameters and
BRDF. NaN or inf input is refused with `NonFiniteError`, like the linear estimators.

The package, one module per concept: `models.model_fit.kernels` (each family's lobe
and derivatives, `MODEL_FIT_FAMILIES`), `models.model_fit.fitter` (the batched solver,
`ModelFitResult`), `models.model_fit.estimator` (`ModelFitEstimator`, the value and its
stored form), `models.model_fit.selection` (``"auto"``: `ModelSelectionEstimator`) and
`models.model_fit.training` (`train_model_fit`, `train_model_selection`) and
`models.model_fit.hemisphere` (`HemisphereFitEstimator`: on a hemisphere rig the same fit
with the surface normal among the unknowns).

Conventions: docs/method.md, 'Conventions' (angles from the normal, camera at -view, luminance
factors). References: G. J. Ward, "Measuring and modeling anisotropic reflection",
SIGGRAPH 1992; R. L. Cook and K. E. Torrance, "A reflectance model for computer
graphics", ACM TOG 1982; G. H. Golub and V. Pereyra, "Separable nonlinear least squares:
the variable projection method", Inverse Problems 2003; K. Madsen, H. B. Nielsen and
O. Tingleff, "Methods for non-linear least squares problems", DTU 2004 (damping updates).
"""

from models.model_fit.estimator import ModelFitEstimator
from models.model_fit.fitter import ModelFitResult
from models.model_fit.hemisphere import HemisphereFitEstimator
from models.model_fit.kernels import MODEL_FIT_FAMILIES
from models.model_fit.selection import AUTO, ModelSelectionEstimator, model_fit_from_stored
from models.model_fit.training import train_model_fit, train_model_selection

__all__ = [
    "AUTO",
    "MODEL_FIT_FAMILIES",
    "HemisphereFitEstimator",
    "ModelFitEstimator",
    "ModelFitResult",
    "ModelSelectionEstimator",
    "model_fit_from_stored",
    "train_model_fit",
    "train_model_selection",
]
