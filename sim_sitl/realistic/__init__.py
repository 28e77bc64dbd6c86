"""The realistic perception error profile (issue 14): depth and detector errors fitted to real networks
on real KITTI frames where data exists (`fit_pydnet`, `fit_yolox`), stated assumptions elsewhere."""
