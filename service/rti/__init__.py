"""RTI interchange: relight/OpenLIME zip exports of objects and their routes.

`service.rti.export` writes the zip (info.json, plane images); `service.rti.router` the
routes. The numerical part (bases, fits, quantisation, PCA planes) is `models.rti`.
"""
