# Configuration of openapi-python-client (0.29) for openapi/openapi.json:
#   openapi-python-client generate --path openapi/openapi.json \
#       --config openapi/openapi-python-client.yaml --meta none --output-path brdf_api_client
# The generator knows application/json, multipart and application/octet-stream only; this
# maps the service's binary media types to octet-stream so that their bodies and answers
# are typed as bytes (File in, bytes out) instead of dropped. The requests still carry the
# real media type (Content-Type: application/x-npy). tests/service/test_generated_client.py
# generates a client with this file and fails on any warning.
project_name_override: brdf-api-client
package_name_override: brdf_api_client
content_type_overrides:
  application/x-npy: application/octet-stream
  application/x-npz: application/octet-stream
  application/x-ptm: application/octet-stream
  application/x-rti: application/octet-stream
  application/zip: application/octet-stream
  image/jpeg: application/octet-stream
  image/png: application/octet-stream
  image/tiff: application/octet-stream
  text/x-lp: application/octet-stream
