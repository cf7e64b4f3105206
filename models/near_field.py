"""Estimators that vary across the image under near lights (issue 18 item 3).

With ``camera.pixel_size_cm`` every pixel is its own surface point x on z = 0
(docs/method.md, 'Hemisphere rigs'): each LED reaches it from its own direction and
distance, so the system matrix is H(x) = s L(x) (`models.domain.system_matrix` with
``point_cm=x``) and the estimator trained for the pixel is
W(x) = S H(x)^t (H(x) S H(x)^t + R_nn(x))^-1, with S = R = <f f^t> (``wiener``, b = 0)
or S = C, the samples' covariance (``wiener_affine``, b(x) = mu - W(x) H(x) mu).

Interpolating W between anchor pixels does not reach 1 % of W(x) v: the estimate moves
with the rays across the domain's directions and with H R H^t's conditioning. On a 13 cm
object under 49 LEDs 30-40 cm away, W D(x) trained at 5 x 5 anchors and interpolated
bilinearly, each LED's irradiance change D(x) factored out exactly, is 59-67 % off at
worst (``python -m benchmarks.bench_near_field``, 64 and 128 px images); in trials
9 x 9 anchors only about halved it, the rays' kinks at the domain's triangle edges being
first order. This module
therefore computes each pixel's own estimator, exactly, at the cost of one m x m solve:

- the prior is factored once, S = B B^t (B (n, r), the eigenvectors of S scaled by the
  square roots of its eigenvalues above ``rank_tolerance`` times the largest);
- a pixel's rays are split over the domain (`models.directions.direction_weights`),
  at most 3 directions each, so M(x) = H(x) B (m, r) gathers 3 rows of B per ray;
- v is estimated as f = B M^t (M M^t + R_nn)^-1 (v - H mu) + mu: the pixel's MMSE
  estimate, to the rounding of the solve (R_nn relative: r^2 diag(H R H^t) =
  r^2 (|M_i|^2 [+ (H mu)_i^2]), from the same factor; absolute or full covariance: fixed).

Directional and measured illuminations are the same at every pixel; their rows of M are
computed once.

Offers
------
- `NearFieldEstimator`: the per-pixel estimator, ``estimate(v, points_cm)`` for (P, m)
  pixel values at (P, 3) points, ``estimate_image(v, pixel_size_cm, principal_point_px)``
  for an (H, W, m) image (the same estimates, tiled: an LED whose ray stays in one
  triangle of the domain over a tile has weights affine in x there, so H S H^t and
  S H^t y are products with the tile's constant matrices, without B, and the per-pixel
  work is one m x m solve; the few rays that cross a triangle's edge in a tile are split
  per pixel, through S = B B^t); ``system_matrix(point_cm)`` the pixel's H;
  ``to_stored()`` / ``from_stored(arrays, metadata)`` its stored form (arrays ``B``, ``mu``;
  metadata with ``kind: "near_field"`` and the rig's lights and directions). It is not a
  `models.estimators.BrdfEstimator` kind: its estimate needs each pixel's point.
- `train_near_field(method, illuminations, domain, samples, noise, *, sensitivity)`.
- `pixel_points(shape, pixel_size_cm, principal_point_px=None)`: the frame's
  pixel-to-point map, (H, W, 3) in cm.
- `NEAR_FIELD_METHODS`: ``wiener``, ``wiener_affine``.

For the service (``hemisvc``, ``seams2``): build the estimator once per rig and
estimator request (``train_near_field("wiener", rig_lights, domain, samples, noise,
sensitivity=s)``; the samples are `models.domain.training_samples`), then for an image
(H, W, m): ``points = pixel_points((H, W), pixel_size_cm, principal_point_px)`` and
``field = est.estimate(v.reshape(-1, m), points.reshape(-1, 3))``, or directly
``est.estimate_image(v, pixel_size_cm, principal_point_px)``, in bands of rows (a band
from row r0 has the principal point (cx, cy - r0)).

Reference: the patent's eq. 22 (the Wiener estimator) at each pixel; the push of a
low-rank prior through the solve is the standard Gaussian-process posterior mean in a
finite basis (C. E. Rasmussen and C. K. I. Williams, Gaussian Processes for Machine
Learning, 2006, section 2.1); the LED model of Queau et al. (2018).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from models._validation import finite_array, positive
from models.directions import DirectionSet, direction_facets, direction_weights
from models.domain import AnyIllumination, light_matrix, system_matrix
from models.errors import IllConditionedError, InvalidInputError, ShapeError, UnknownNameError
from models.lights import PointLight, PointLights, illumination_from_spec, illumination_to_spec
from models.lights.hemisphere import led_rays
from models.noise import NoiseModel, RelativeNoise, noise_from_spec

__all__ = [
    "NEAR_FIELD_METHODS",
    "NearFieldEstimator",
    "pixel_points",
    "train_near_field",
]

Array = NDArray[np.float64]

NEAR_FIELD_METHODS = ("wiener", "wiener_affine")
"""The linear MMSE methods whose estimator is computed at each pixel."""

_BLOCK_VALUES = 4_000_000
"""Gathered values per block of pixels (B's rows for each ray): bounds the work memory."""


class NearFieldEstimator:
    """A linear MMSE estimator computed at each pixel's own system matrix H(x).

    Build one with `train_near_field`.

    Parameters
    ----------
    illuminations : sequence of HemisphereLight or MeasuredDistribution
        The rig's m illuminations.
    domain : DirectionSet
        The rig's n directions.
    B : (n, r) ndarray
        The prior's factor, S = B B^t.
    mu : (n,) ndarray
        The prior mean (zeros for ``wiener``).
    noise : NoiseModel
        The noise model.
    sensitivity : float
        The camera sensitivity s.
    method : str
        ``wiener`` or ``wiener_affine``.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.lights import PointLight
    >>> rig = [PointLight((x, y, 30.0), mu=1.0) for x, y in ((10, 0), (0, 10), (-10, -10))]
    >>> samples = np.random.default_rng(0).uniform(0.1, 1.0, (50, hemisphere(30).n))
    >>> est = train_near_field("wiener", rig, hemisphere(30), samples, {"relative": 0.02})
    >>> est.estimate(np.ones((2, 3)), [[0, 0, 0], [5, 5, 0]]).shape
    (2, 29)
    """

    def __init__(
        self,
        illuminations: Sequence[AnyIllumination],
        domain: DirectionSet,
        B: Array,
        mu: Array,
        noise: NoiseModel,
        sensitivity: float,
        method: str,
    ) -> None:
        self.illuminations = tuple(illuminations)
        self.domain = domain
        self.B = B
        self.mu = mu
        self.noise = noise
        self.sensitivity = sensitivity
        self.method = method
        self.m = len(self.illuminations)
        self.n = domain.n
        varying = [isinstance(i, PointLight | PointLights) for i in self.illuminations]
        self._varying = np.flatnonzero(varying)
        self._fixed = np.flatnonzero(~np.asarray(varying))
        fixed = [self.illuminations[i] for i in self._fixed]
        L_fixed = light_matrix(fixed, domain) if fixed else np.zeros((0, domain.n))
        self._H_fixed = sensitivity * L_fixed
        self._M_fixed = self._H_fixed @ B
        self._S: tuple[Array, Array, Array] | None = None
        self._Hmu_fixed = sensitivity * (L_fixed @ mu)
        sources = [
            light.points if isinstance(light, PointLights) else (light,)
            for light in (self.illuminations[i] for i in self._varying)
        ]
        leds = [p for group in sources for p in group]  # type: ignore[attr-defined]
        self._ray_counts = np.array([len(group) for group in sources], dtype=np.intp)
        self._leds = (
            np.array([p.position_cm for p in leds]).reshape(-1, 3),
            np.array([p.resolved_axis() for p in leds]).reshape(-1, 3),
            np.array([p.mu for p in leds]),
            np.array([float(np.mean(p.intensity)) for p in leds]),
        )
        # each varying illumination sums its rays: a (m_varying, K) 0/1 matrix
        owner = np.repeat(np.arange(self._varying.size), self._ray_counts)
        self._single = bool(np.all(self._ray_counts == 1))
        self._owner = (owner[None, :] == np.arange(self._varying.size)[:, None]).astype(float)

    def to_stored(self) -> tuple[dict[str, Array], dict[str, Any]]:
        """The stored form: the factor's arrays and JSON metadata (`from_stored` inverts).

        Returns
        -------
        arrays : dict
            ``B`` (n, r) and ``mu`` (n,).
        metadata : dict
            ``kind`` ("near_field"), ``method``, ``noise``, ``sensitivity``,
            ``illuminations`` (their rig JSON) and ``directions`` (the domain's).

        Examples
        --------
        >>> from models.directions import hemisphere
        >>> from models.lights import PointLight
        >>> est = train_near_field("wiener", [PointLight((0.0, 0.0, 10.0))], hemisphere(30),
        ...                        np.ones((3, 29)))
        >>> arrays, metadata = est.to_stored()
        >>> sorted(arrays), metadata["kind"], metadata["directions"]
        (['B', 'mu'], 'near_field', {'hemisphere': {'resolution_deg': 30.0}})
        """
        metadata = {
            "kind": "near_field",
            "method": self.method,
            "noise": self.noise.to_spec(),
            "sensitivity": self.sensitivity,
            "illuminations": [illumination_to_spec(i) for i in self.illuminations],
            "directions": self.domain.to_spec(),
        }
        return {"B": self.B, "mu": self.mu}, metadata

    @classmethod
    def from_stored(
        cls, arrays: Mapping[str, ArrayLike], metadata: Mapping[str, Any]
    ) -> NearFieldEstimator:
        """Rebuild a stored near-field estimator (see `to_stored`).

        Parameters
        ----------
        arrays : mapping
            ``B`` and ``mu``.
        metadata : mapping
            As `to_stored` writes it.

        Returns
        -------
        NearFieldEstimator

        Raises
        ------
        InvalidInputError
            Missing members, or arrays that do not fit the domain.

        Examples
        --------
        >>> from models.directions import hemisphere
        >>> from models.lights import PointLight
        >>> est = train_near_field("wiener", [PointLight((0.0, 0.0, 10.0))], hemisphere(30),
        ...                        np.ones((3, 29)))
        >>> again = NearFieldEstimator.from_stored(*est.to_stored())
        >>> bool(np.array_equal(again.B, est.B)), again.method
        (True, 'wiener')
        """
        missing = sorted({"B", "mu"} - set(arrays)) + sorted(
            {"method", "noise", "sensitivity", "illuminations", "directions"} - set(metadata)
        )
        if missing or metadata.get("kind") != "near_field":
            raise InvalidInputError(
                f"not a stored near-field estimator (kind {metadata.get('kind')!r}, missing "
                f"{missing})"
            )
        domain = DirectionSet.from_spec(metadata["directions"])
        B = np.ascontiguousarray(finite_array(arrays["B"], "stored B"))
        mu = np.array(finite_array(arrays["mu"], "stored mu"))
        if B.ndim != 2 or B.shape[0] != domain.n or mu.shape != (domain.n,):
            raise ShapeError(
                f"stored B {B.shape} and mu {mu.shape} do not fit the domain's n = {domain.n}"
            )
        if metadata["method"] not in NEAR_FIELD_METHODS:
            raise UnknownNameError(f"unknown near-field method {metadata['method']!r}")
        illuminations = [illumination_from_spec(spec) for spec in metadata["illuminations"]]
        return cls(
            illuminations,
            domain,
            B,
            mu,
            noise_from_spec(metadata["noise"]),
            positive(metadata["sensitivity"], "sensitivity s"),
            str(metadata["method"]),
        )

    def system_matrix(self, point_cm: ArrayLike) -> Array:
        """H(x) of one surface point (`models.domain.system_matrix`).

        Parameters
        ----------
        point_cm : (3,) array_like

        Returns
        -------
        H : (m, n) ndarray

        Examples
        --------
        >>> from models.directions import hemisphere
        >>> from models.lights import PointLight
        >>> est = train_near_field("wiener", [PointLight((0.0, 0.0, 10.0), intensity=100.0)],
        ...                        hemisphere(30), np.ones((3, 29)))
        >>> float(est.system_matrix([0, 0, 0]).sum())
        1.0
        """
        return system_matrix(self.illuminations, self.domain, self.sensitivity, point_cm=point_cm)

    def estimators_at(self, points_cm: ArrayLike) -> tuple[Array, Array, Array]:
        """Each point's own estimator f = W(x) v + b(x), and its H(x)'s row sums.

        Parameters
        ----------
        points_cm : (P, 3) array_like

        Returns
        -------
        W : (P, n, m) ndarray
            W(x) = S H(x)^t (H(x) S H(x)^t + R_nn(x))^-1.
        b : (P, n) ndarray
            mu - W(x) H(x) mu (zeros for ``wiener``).
        d : (P, m) ndarray
            H(x) 1: s times each illumination's irradiance at x.

        Examples
        --------
        >>> from models.directions import hemisphere
        >>> from models.lights import PointLight
        >>> est = train_near_field("wiener", [PointLight((0.0, 0.0, 10.0))], hemisphere(30),
        ...                        np.ones((3, 29)), {"sigma": 0.01})
        >>> W, b, d = est.estimators_at([[0.0, 0.0, 0.0]])
        >>> W.shape, bool(np.allclose(d, est.system_matrix([0, 0, 0]).sum(axis=1)))
        ((1, 29, 1), True)
        """
        points = finite_array(points_cm, "points_cm")
        if points.ndim != 2 or points.shape[1] != 3:
            raise ShapeError(f"points_cm must be (P, 3), got shape {points.shape}")
        M, Hmu = self._rows(points)
        G = M @ M.transpose(0, 2, 1) + self._noise(M, Hmu)
        try:
            Wt = np.linalg.solve(G, M) @ self.B.T  # (P, m, n): G^-1 M B^t
        except np.linalg.LinAlgError:
            raise IllConditionedError(
                "H R H^t + R_nn is singular at one of these points; the lights give no "
                "independent signal there (add noise to the model or lights to the rig)"
            ) from None
        W = Wt.transpose(0, 2, 1)
        b = self.mu - np.einsum("pnm,pm->pn", W, Hmu)
        return W, b, self.row_sums(points)

    def row_sums(self, points_cm: ArrayLike) -> Array:
        """H(x) 1 (P, m) at P points: s times each illumination's irradiance there.

        Examples
        --------
        >>> from models.directions import hemisphere
        >>> from models.lights import PointLight
        >>> est = train_near_field("wiener", [PointLight((0.0, 0.0, 10.0), intensity=100.0)],
        ...                        hemisphere(30), np.ones((3, 29)))
        >>> est.row_sums([[0.0, 0.0, 0.0]]).tolist()
        [[1.0]]
        """
        points = finite_array(points_cm, "points_cm").reshape(-1, 3)
        d = np.empty((len(points), self.m))
        d[:, self._fixed] = self._H_fixed.sum(axis=1)
        if self._varying.size:
            _, E = led_rays(*self._leds, points)  # (P, K)
            d[:, self._varying] = self.sensitivity * (E @ self._owner.T)
        return d

    def _rows(self, points: Array) -> tuple[Array, Array]:
        """M(x) = H(x) B (P, m, r) and H(x) mu (P, m) at P points."""
        P = points.shape[0]
        M = np.empty((P, self.m, self.B.shape[1]))
        Hmu = np.empty((P, self.m))
        M[:, self._fixed] = self._M_fixed
        Hmu[:, self._fixed] = self._Hmu_fixed
        if not self._varying.size:
            return M, Hmu
        per_ray, per_ray_mu = self._ray_rows(points, slice(None))
        K = per_ray.shape[1]
        if self._varying.size == K:  # one ray per illumination
            M_varying, Hmu_varying = per_ray, per_ray_mu
        else:
            M_varying = self._owner @ per_ray
            Hmu_varying = per_ray_mu @ self._owner.T
        M[:, self._varying] = M_varying
        Hmu[:, self._varying] = Hmu_varying
        return M, Hmu

    def _ray_rows(self, points: Array, rays: slice | NDArray[np.bool_]) -> tuple[Array, Array]:
        """Each LED ray's row of M = H B (P, k, r) and of H mu (P, k) at P points: its
        (at most 3) rows of B, weighted by s E a_k, as one sparse-dense product."""
        S, a, mu, intensity = (x[rays] for x in self._leds)
        w, E = led_rays(S, a, mu, intensity, points)  # (P, k, 3), (P, k)
        P, k = E.shape
        A = direction_weights(self.domain, w.reshape(-1, 3))  # (P k, n), <= 3 per row
        A.data *= np.repeat(self.sensitivity * E.reshape(-1), np.diff(A.indptr))
        return (A @ self.B).reshape(P, k, -1), (A @ self.mu).reshape(P, k)

    def _noise(self, M: Array, Hmu: Array) -> Array:
        """R_nn(x) (P, m, m): relative noise from the pixel's signal power, else fixed."""
        P = M.shape[0]
        if isinstance(self.noise, RelativeNoise):
            power = np.einsum("pir,pir->pi", M, M)
            if self.method == "wiener_affine":
                power = power + Hmu * Hmu  # R = C + mu mu^t
            R_nn = np.zeros((P, self.m, self.m))
            R_nn[:, np.arange(self.m), np.arange(self.m)] = self.noise.r**2 * power
            return R_nn
        fixed = self.noise.covariance(np.zeros((self.m, 1)), np.zeros((1, 1)))
        return np.broadcast_to(fixed, (P, self.m, self.m))

    def estimate(self, v: ArrayLike, points_cm: ArrayLike) -> Array:
        """The estimate of each pixel by the estimator trained at its own point.

        Parameters
        ----------
        v : (P, m) array_like
            Pixel values.
        points_cm : (P, 3) or (P, 2) array_like
            Each pixel's surface point in cm (z = 0 when only x, y are given).

        Returns
        -------
        f : (P, n) ndarray

        Raises
        ------
        ShapeError
            Values or points of the wrong shape.
        NonFiniteError
            NaN or inf among them.
        RayOffGridError
            A ray outside the domain or an LED not above a point.
        IllConditionedError
            A pixel whose H R H^t + R_nn is singular.

        Examples
        --------
        >>> from models.directions import hemisphere
        >>> from models.lights import PointLight
        >>> rig = [PointLight((10.0 * x, 0.0, 30.0), mu=1.0) for x in (-1, 0, 1)]
        >>> est = train_near_field("wiener", rig, hemisphere(30), np.eye(29) + 0.5,
        ...                        {"sigma": 1e-3})
        >>> est.estimate([[1e-3, 1e-3, 1e-3]], [[1.0, 2.0]]).shape
        (1, 29)
        """
        values = finite_array(v, "pixel values")
        points = finite_array(points_cm, "points_cm")
        if values.ndim != 2 or values.shape[1] != self.m:
            raise ShapeError(f"pixel values must be (P, {self.m}), got shape {values.shape}")
        if points.ndim != 2 or points.shape[1] not in (2, 3) or len(points) != len(values):
            raise ShapeError(
                f"points_cm must be ({len(values)}, 3) or ({len(values)}, 2), got shape "
                f"{points.shape}"
            )
        if points.shape[1] == 2:
            points = np.hstack((points, np.zeros((len(points), 1))))
        out = np.empty((len(values), self.n))
        rays = max(1, int(self._ray_counts.sum()))
        step = max(1, _BLOCK_VALUES // (3 * rays * self.B.shape[1]))
        for start in range(0, len(values), step):
            block = slice(start, start + step)
            out[block] = self._estimate_block(values[block], points[block])
        return out

    def estimate_image(
        self,
        v: ArrayLike,
        pixel_size_cm: float,
        principal_point_px: tuple[float, float] | None = None,
        *,
        tile: int = 16,
    ) -> Array:
        """`estimate` of every pixel of an image, its points from `pixel_points`.

        The same estimates, faster: an LED whose ray stays in one triangle of the domain
        over a tile of pixels (checked at the tile's corners: the points whose ray lies in
        a triangle form a convex region of the plane, as its barycentric coordinates are
        T (S - x) up to a positive scale, affine in x) needs no search of the domain at
        its pixels; the other LEDs' rays are split as `estimate` splits them. Rigs with
        several LEDs per illumination go through `estimate`.

        Parameters
        ----------
        v : (H, W, m) or (H, W, C, m) array_like
            The image's pixel values (C vectors per pixel: colour channels, each pixel's
            solve factored once for all of them).
        pixel_size_cm : float
            The side of a pixel on the object, > 0.
        principal_point_px : (cx, cy), optional
            As `pixel_points`.
        tile : int
            The side of a tile in pixels, >= 2.

        Returns
        -------
        f : (H, W, n) or (H, W, C, n) ndarray

        Examples
        --------
        >>> from models.directions import hemisphere
        >>> from models.lights import PointLight
        >>> rig = [PointLight((10.0 * x, 5.0, 30.0), mu=1.0) for x in (-1, 0, 1)]
        >>> est = train_near_field("wiener", rig, hemisphere(30), np.eye(29) + 0.5,
        ...                        {"sigma": 1e-3})
        >>> v = np.full((4, 5, 3), 1e-3)
        >>> f = est.estimate_image(v, 1.0)
        >>> points = pixel_points((4, 5), 1.0).reshape(-1, 3)
        >>> bool(np.allclose(f.reshape(-1, 29), est.estimate(v.reshape(-1, 3), points)))
        True
        """
        values = finite_array(v, "pixel values")
        if values.ndim not in (3, 4) or values.shape[-1] != self.m:
            raise ShapeError(
                f"an image must be (H, W, {self.m}) or (H, W, C, {self.m}), got shape "
                f"{values.shape}"
            )
        if isinstance(tile, bool) or not isinstance(tile, int) or tile < 2:
            raise InvalidInputError(f"tile must be an integer >= 2, got {tile!r}")
        rows, cols = values.shape[:2]
        C = values.shape[2] if values.ndim == 4 else 1
        points = pixel_points((rows, cols), pixel_size_cm, principal_point_px)
        out = np.empty((rows, cols, C, self.n))
        for r0 in range(0, rows, tile):
            for c0 in range(0, cols, tile):
                block = (slice(r0, r0 + tile), slice(c0, c0 + tile))
                shape = points[block].shape[:2]
                flat = points[block].reshape(-1, 3)
                tile_v = values[block].reshape(len(flat), C, self.m)
                if self._single:
                    f = self._tile_estimate(tile_v.transpose(0, 2, 1), points[block])
                else:  # several LEDs an illumination: each vector through its pixel's rows
                    M, Hmu = self._rows(flat)
                    f = self._solve(tile_v.reshape(-1, self.m), *(
                        np.repeat(a, C, axis=0) for a in (M, Hmu)))  # fmt: skip
                out[block] = f.reshape(*shape, C, self.n)
        return out if values.ndim == 4 else out[:, :, 0]

    def _estimate_block(self, v: Array, points: Array) -> Array:
        M, Hmu = self._rows(points)
        return self._solve(v, M, Hmu)

    def _gram(self) -> tuple[Array, Array, Array]:
        """S = B B^t (n, n), S H_f^t (n, m_f) and H_f S H_f^t of the fixed rows, once."""
        if self._S is None:
            S = self.B @ self.B.T
            self._S = (S, S @ self._H_fixed.T, self._M_fixed @ self._M_fixed.T)
        return self._S

    def _tile_estimate(self, v: Array, points: Array) -> Array:
        """The estimates f (P, C, n) of a tile of pixels (h, w, 3) of single-LED
        illuminations, v (P, m, C) C vectors a pixel.

        An LED whose ray stays in one triangle of the domain over the tile (checked at
        its corners: that region is convex) has barycentric weights l_i(x) = T_i (S_i - x),
        affine in x, so its row of H(x) is g_i(x) sum_k phi_k(x) h_ik with phi = (1, x - x0)
        and g_i = s E_i / sum(l_i); fixed illuminations are rows with g = 1 and phi_0 only.
        Among these rows H S H^t = g g^t o sum_kl phi_k phi_l Q_kl (Q = h S h^t) and
        their part of f = S H^t y + mu is sum_ik g_i y_i phi_k (S h_ik^t): products with
        the tile's constant C = S h^t and Q. The other LEDs' rows are split per pixel as
        `estimate` splits them (at most 3 directions), through S.
        """
        S, _, _ = self._gram()
        flat = points.reshape(-1, 3)
        P, m, n = len(flat), self.m, self.n
        x0 = flat.mean(axis=0)
        moving = np.flatnonzero(np.ptp(flat, axis=0) > 0.0)
        phi = np.hstack((np.ones((P, 1)), (flat - x0)[:, moving]))  # (P, d)
        d = phi.shape[1]
        corners = points[[0, 0, -1, -1], [0, -1, 0, -1]]
        w, _ = led_rays(*self._leds, corners)  # (4, K, 3)
        vertices, T = direction_facets(self.domain, w.reshape(-1, 3))
        vertices, T = vertices.reshape(4, -1, 3), T.reshape(4, -1, 3, 3)
        planar = np.all(vertices == vertices[:1], axis=(0, 2))  # (K,): one triangle
        _, E = led_rays(*self._leds, flat)  # (P, K)
        C, Q, hmu, gains = self._structured(phi, E, planar, vertices[0], T[0], x0, moving)
        order = np.concatenate((self._varying[planar], self._fixed, self._varying[~planar]))
        ms = C.shape[1]
        phi2 = (phi[:, :, None] * phi[:, None, :]).reshape(P, d * d)
        G = np.empty((P, m, m))
        G[:, :ms, :ms] = (phi2 @ Q.transpose(1, 3, 0, 2).reshape(d * d, ms * ms)).reshape(
            P, ms, ms
        ) * (gains[:, :, None] * gains[:, None, :])
        Hmu = np.empty((P, m))
        Hmu[:, :ms] = gains * (phi @ hmu.T)
        C_flat = C.reshape(n, ms * d)
        if ms < m:  # the rays that cross a triangle's edge in the tile
            A = self._ray_weights(flat, ~planar)  # (P k, n), <= 3 per row
            k = m - ms
            AC = (A @ C_flat).reshape(P, k, ms, d)
            G[:, ms:, :ms] = np.einsum("pisd,pd->pis", AC, phi) * gains[:, None, :]
            G[:, :ms, ms:] = G[:, ms:, :ms].transpose(0, 2, 1)
            AS = (A @ S).reshape(P, k, n)
            index, weight = _padded(A, 3)  # (P k, 3): the rows' directions and weights
            gathered = np.take_along_axis(AS, index.reshape(P, 1, 3 * k), axis=2)
            G[:, ms:, ms:] = (gathered.reshape(P, k, k, 3) * weight.reshape(P, 1, k, 3)).sum(3)
            Hmu[:, ms:] = (A @ self.mu).reshape(P, k)
        self._add_noise(G, Hmu, order)
        values = v[:, order]
        y = _solve_pixels(
            G, values - Hmu[..., None] if self.method == "wiener_affine" else values
        )  # (P, m, C)
        z = np.einsum("pic,pd->pcid", gains[:, :, None] * y[:, :ms], phi)
        f = (z.reshape(P * v.shape[2], ms * d) @ C_flat.T).reshape(P, -1, n) + self.mu
        if ms < m:
            f += np.einsum("pic,pin->pcn", y[:, ms:], AS)
        return f

    def _structured(self, phi, E, planar, vertices, T, x0, moving) -> tuple[Array, ...]:
        """C = S h^t (n, ms, d), Q = h S h^t (ms, d, ms, d), h mu (ms, d) and the gains g
        (P, ms) of a tile's rows with weights affine in phi: planar LEDs, then fixed."""
        S, SH_f, HSH_f = self._gram()
        d = phi.shape[1]
        V = vertices[planar]  # (kp, 3)
        T_p = T[planar]
        Lam = np.concatenate(
            (np.einsum("kij,kj->ki", T_p, self._leds[0][planar] - x0)[..., None],
             -T_p[:, :, moving]), axis=2)  # (kp, 3, d), l_i = Lam_i phi  # fmt: skip
        gains = np.hstack(
            (self.sensitivity * E[:, planar] / (phi @ Lam.sum(axis=1).T),
             np.ones((len(phi), self._fixed.size))))  # fmt: skip
        kp, mf = V.shape[0], self._fixed.size
        C = np.zeros((self.n, kp + mf, d))
        C[:, :kp] = np.einsum("nka,kad->nkd", S[:, V], Lam)
        C[:, kp:, 0] = SH_f
        Q = np.zeros((kp + mf, d, kp + mf, d))
        Q[:kp] = np.einsum("kad,kajl->kdjl", Lam, C[V])
        Q[kp:, 0] = (self._H_fixed @ C.reshape(self.n, -1)).reshape(mf, kp + mf, d)
        Q[kp:, 0, kp:, 0] = HSH_f  # the same, kept symmetric
        hmu = np.zeros((kp + mf, d))
        hmu[:kp] = np.einsum("kad,ka->kd", Lam, self.mu[V])
        hmu[kp:, 0] = self._Hmu_fixed
        return C, Q, hmu, gains

    def _ray_weights(self, points: Array, rays: NDArray[np.bool_]) -> Any:
        """H(x)'s rows of the chosen LEDs at P points, (P k, n) sparse: s E a_k."""
        S, a, mu, intensity = (x[rays] for x in self._leds)
        w, E = led_rays(S, a, mu, intensity, points)  # (P, k, 3), (P, k)
        A = direction_weights(self.domain, w.reshape(-1, 3))
        A.data *= np.repeat(self.sensitivity * E.reshape(-1), np.diff(A.indptr))
        return A

    def _add_noise(self, G: Array, Hmu: Array, order: NDArray[np.intp]) -> None:
        """G += R_nn(x), rows in ``order``: relative from the pixel's signal, else fixed."""
        diagonal = np.arange(self.m)
        if isinstance(self.noise, RelativeNoise):
            power = G[:, diagonal, diagonal]
            if self.method == "wiener_affine":
                power = power + Hmu * Hmu  # R = C + mu mu^t
            G[:, diagonal, diagonal] += self.noise.r**2 * power
            return
        fixed = self.noise.covariance(np.zeros((self.m, 1)), np.zeros((1, 1)))
        G += fixed[np.ix_(order, order)]

    def _solve(self, v: Array, M: Array, Hmu: Array) -> Array:
        """f = B M^t (M M^t + R_nn)^-1 (v - H mu) + mu for P pixels' M (P, m, r)."""
        G = M @ M.transpose(0, 2, 1) + self._noise(M, Hmu)
        rhs = v - Hmu if self.method == "wiener_affine" else v
        y = _solve_pixels(G, rhs)
        coefficients = np.matmul(y[:, None, :], M)[:, 0]  # M^t y, (P, r)
        return coefficients @ self.B.T + self.mu


def _padded(A: Any, width: int) -> tuple[NDArray[np.intp], Array]:
    """A CSR matrix with at most ``width`` entries a row as (rows, width) columns and
    values, padded with column 0 and value 0."""
    counts = np.diff(A.indptr)
    rows = np.repeat(np.arange(A.shape[0]), counts)
    slot = np.arange(A.nnz) - np.repeat(A.indptr[:-1], counts)
    index = np.zeros((A.shape[0], width), dtype=np.intp)
    value = np.zeros((A.shape[0], width))
    index[rows, slot] = A.indices
    value[rows, slot] = A.data
    return index, value


def _solve_pixels(G: Array, rhs: Array) -> Array:
    """y = G^-1 rhs for each pixel's G (P, m, m), rhs (P, m) or (P, m, C); a singular G
    refused. Cholesky (`models.pixel_solve`); a G it finds not positive definite by
    rounding goes through LU."""
    from models.pixel_solve import cholesky_solve  # numba, imported when first solving

    columns = rhs if rhs.ndim == 3 else rhs[..., None]
    y, failed = cholesky_solve(G, columns)
    try:
        if failed.any():
            y[failed] = np.linalg.solve(G[failed], columns[failed])
    except np.linalg.LinAlgError:
        raise IllConditionedError(
            "H R H^t + R_nn is singular at a pixel of this block; the lights give no "
            "independent signal there (add noise to the model or lights to the rig)"
        ) from None
    return y if rhs.ndim == 3 else y[..., 0]


def train_near_field(
    method: str,
    illuminations: Sequence[AnyIllumination],
    domain: DirectionSet,
    samples: ArrayLike,
    noise: NoiseModel | Mapping[str, Any] | None = None,
    *,
    sensitivity: float = 1.0,
    rank_tolerance: float = 1e-12,
) -> NearFieldEstimator:
    """Factor a prior once for estimators trained at each pixel's own H(x).

    Parameters
    ----------
    method : str
        ``wiener`` (S = R = <f f^t>) or ``wiener_affine`` (S = C, with the mean).
    illuminations : sequence of HemisphereLight or MeasuredDistribution
        The rig's m illuminations.
    domain : DirectionSet
        The rig's directions.
    samples : (N, n) array_like
        Training fields on the domain (`models.domain.training_samples`).
    noise : NoiseModel or mapping or None
        The noise model (`models.noise.noise_from_spec`).
    sensitivity : float
        The camera sensitivity s, > 0.
    rank_tolerance : float
        Eigenvalues of S below this times the largest are dropped from its factor.

    Returns
    -------
    NearFieldEstimator

    Raises
    ------
    UnknownNameError
        Another method.
    ShapeError, NonFiniteError, InvalidInputError
        Samples not (N, n) or not finite, a domain that is not a `DirectionSet`, a prior
        without signal.

    Examples
    --------
    >>> from models.directions import hemisphere
    >>> from models.lights import DirectionalLight
    >>> est = train_near_field("wiener_affine", [DirectionalLight((0, 0, 1))], hemisphere(30),
    ...                        np.random.default_rng(1).uniform(size=(40, 29)))
    >>> est.method, est.B.shape[0]
    ('wiener_affine', 29)
    """
    if method not in NEAR_FIELD_METHODS:
        raise UnknownNameError(
            f"unknown near-field method {method!r}; expected one of {list(NEAR_FIELD_METHODS)}"
        )
    if not isinstance(domain, DirectionSet):
        raise InvalidInputError(
            f"near lights vary across the image on hemisphere rigs: the domain must be a "
            f"DirectionSet, got {type(domain).__name__}"
        )
    s = positive(sensitivity, "sensitivity s")
    F = finite_array(samples, "training samples")
    if F.ndim != 2 or F.shape[1] != domain.n or F.shape[0] == 0:
        raise ShapeError(
            f"training samples must have shape (N, {domain.n}) with N >= 1, got {F.shape}"
        )
    mu = F.mean(axis=0) if method == "wiener_affine" else np.zeros(domain.n)
    centred = F - mu
    S = centred.T @ centred / F.shape[0]
    eigenvalues, vectors = scipy.linalg.eigh(S)
    if not eigenvalues[-1] > 0.0:
        raise InvalidInputError("the training samples have no signal (their S is zero)")
    kept = eigenvalues > rank_tolerance * eigenvalues[-1]
    B = np.ascontiguousarray(vectors[:, kept] * np.sqrt(eigenvalues[kept]))  # rows gathered
    return NearFieldEstimator(illuminations, domain, B, mu, noise_from_spec(noise), s, method)


def pixel_points(
    shape: tuple[int, int],
    pixel_size_cm: float,
    principal_point_px: tuple[float, float] | None = None,
) -> Array:
    """Each pixel's surface point: pixel (col, row) is ((col - cx) p, (cy - row) p, 0).

    Parameters
    ----------
    shape : (H, W) tuple of int
        The image's rows and columns.
    pixel_size_cm : float
        p, the side of a pixel on the object in cm, > 0.
    principal_point_px : (cx, cy) tuple of float, optional
        Default ((W - 1)/2, (H - 1)/2), the image's centre.

    Returns
    -------
    (H, W, 3) ndarray

    Examples
    --------
    >>> pixel_points((2, 3), 0.5)[:, :, :2].tolist()
    [[[-0.5, 0.25], [0.0, 0.25], [0.5, 0.25]], [[-0.5, -0.25], [0.0, -0.25], [0.5, -0.25]]]
    """
    rows, cols = (int(k) for k in shape)
    if rows < 1 or cols < 1:
        raise ShapeError(f"an image shape must be (H, W) with H, W >= 1, got {shape!r}")
    p = positive(pixel_size_cm, "pixel_size_cm")
    cx, cy = ((cols - 1) / 2.0, (rows - 1) / 2.0) if principal_point_px is None else (
        float(principal_point_px[0]), float(principal_point_px[1])
    )  # fmt: skip
    points = np.zeros((rows, cols, 3))
    points[..., 0] = (np.arange(cols) - cx)[None, :] * p
    points[..., 1] = (cy - np.arange(rows))[:, None] * p
    return points
