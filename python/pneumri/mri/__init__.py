"""MRI compatibility evaluation: SNR of DICOM images, SNR loss and a report.

Typical use::

    from pneumri.mri import read_image, load_regions, snr_single, snr_loss

    rois = load_regions("examples/mri_rois.toml")
    base = snr_single(read_image("static.dcm"), rois.signal_region, rois.noise_region)
    moving = snr_single(read_image("moving.dcm"), rois.signal_region, rois.noise_region)
    print(base.snr, moving.snr, snr_loss(base, moving).loss_pct)

See ``docs/mri.md`` for the methods and their assumptions.
"""

from pneumri.mri.io import AcquisitionInfo, MRImage, read_image, read_series
from pneumri.mri.regions import Circle, Rect, Region, RegionSet, load_regions, parse_region
from pneumri.mri.report import Report, ReportRow, plot_regions, write_report
from pneumri.mri.snr import (
    METHODS,
    RAYLEIGH_MEAN_FACTOR,
    RAYLEIGH_SD_FACTOR,
    SNRLoss,
    SNRResult,
    snr_difference,
    snr_loss,
    snr_single,
)

__all__ = [
    "AcquisitionInfo",
    "MRImage",
    "read_image",
    "read_series",
    "Region",
    "Rect",
    "Circle",
    "RegionSet",
    "load_regions",
    "parse_region",
    "SNRResult",
    "SNRLoss",
    "METHODS",
    "RAYLEIGH_SD_FACTOR",
    "RAYLEIGH_MEAN_FACTOR",
    "snr_single",
    "snr_difference",
    "snr_loss",
    "Report",
    "ReportRow",
    "write_report",
    "plot_regions",
]
