"""RTI interchange, the numerical part: light bases, fits, quantisation, PCA planes.

- `models.rti.bases`: PTM, HSH and bilinear light bases as relight and OpenLIME define
  them.
- `models.rti.fit`: least-squares fits into a basis; 8-bit quantisation of planes.
- `models.rti.planes`: the planes of an export as affine maps of a linear estimator's
  pixel vectors (basis fits, and PCA planes over a light basis that carry the
  estimator's own relighting).

Files (zip, info.json, images, ``.ptm``/``.rti``) are `service.rti`'s.
"""
