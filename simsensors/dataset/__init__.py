"""Datasets written by ``simsensors render`` and read back by ``ss.open_dataset``."""
from .io import (DEPTH_SCALE_M, Dataset, DatasetError, dataset_complete, open_dataset, trajectory_indices,
                 write_dataset)

__all__ = ["DEPTH_SCALE_M", "Dataset", "DatasetError", "dataset_complete", "open_dataset", "trajectory_indices",
           "write_dataset"]
