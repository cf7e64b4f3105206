"""Near-field light distributions (`models.lights.rays`, re-exported here)."""

from models.lights.rays import *  # noqa: F403
from models.lights.rays import __all__  # noqa: F401
