"""Reflectance families in luminance factors (`models.reflectance.lobes`, re-exported here)."""

from models.reflectance.lobes import *  # noqa: F403
from models.reflectance.lobes import __all__  # noqa: F401
