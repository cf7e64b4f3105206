"""The named priors resource: ``GET /v1/priors`` (issue 10)."""
