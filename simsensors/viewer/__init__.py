"""Viewing datasets in Rerun (the optional ``view`` extra): ``view_dataset(path, save=..., spawn=...)``,
``simsensors view DIR [--save FILE.rrd]``. Importing this package does not import Rerun."""
from .rerun_log import (MAX_POINTS, VIEW_EXTRA_MESSAGE, ViewError, ViewExtraMissing, log_dataset, log_frame,
                        log_models, view_dataset)

__all__ = ["view_dataset", "log_dataset", "log_frame", "log_models", "ViewError", "ViewExtraMissing",
           "VIEW_EXTRA_MESSAGE", "MAX_POINTS"]
