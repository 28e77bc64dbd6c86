"""Paper-style evaluation (`neo-flight eval`): labelled datasets, KITTI, metrics, runner, report.

Submodules: `dataset` (the labelled-dataset format), `kitti` (KITTI object-benchmark reader),
`metrics` (error statistics, quadrant matrix), `runner` (calibrate on the calibration subset,
evaluate the rest), `report` (results.json / results.csv / report.md / figures), `paper_values`
(the paper's reported numbers, cited beside ours).
"""
from neo_flight.evaluation.dataset import (
    DatasetError,
    DatasetWriter,
    FrameLabel,
    LabelledDataset,
    ObjectLabel,
    read_dataset,
    write_dataset,
)
from neo_flight.evaluation.metrics import EstimateRecord, ErrorStats, error_stats, group_stats, quadrant_matrix

__all__ = [
    "DatasetError",
    "DatasetWriter",
    "FrameLabel",
    "LabelledDataset",
    "ObjectLabel",
    "read_dataset",
    "write_dataset",
    "EstimateRecord",
    "ErrorStats",
    "error_stats",
    "group_stats",
    "quadrant_matrix",
]
