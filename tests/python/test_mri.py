"""Tests of pneumri.mri: DICOM reading, regions, SNR methods, SNR loss, report, CLI.

Synthetic phantom (written as real DICOM files with pydicom)
------------------------------------------------------------
A 256 x 256 magnitude image ``|A + n_re + i n_im|`` with a uniform disc of
amplitude A = 800 (radius 80 px) and Gaussian noise sigma = 20 per channel: the
true SNR is A / sigma = 40.  The pixels are stored as uint16 with rescale slope
0.5 and intercept -100 (quantisation adds 0.5^2/12 to the variance: 0.005 % of
sigma^2), so ignoring the rescale would be caught.

Why a 3 % tolerance is statistically sound here (n independent pixels):

* single-sd: background rect 256 x 40 = 10240 px; the relative SE of the SD of a
  Rayleigh sample is sqrt((kurtosis - 1) / (4 n)) = 0.74 / sqrt(n) = 0.73 %,
  so 3 % is > 4 SE;
* single-mean: relative SE of the Rayleigh mean is 0.52 / sqrt(n) = 0.51 %;
* difference: signal circle r = 70 px, n = 15380 px; relative SE of the SD of
  the (Gaussian) difference is 1 / sqrt(2 n) = 0.57 %, so 3 % is > 5 SE;
* the signal mean errs by sigma / (A sqrt(n)) < 0.03 % and its Rician bias is
  1 / (2 SNR^2) = 0.03 %.

The RNG seeds are fixed, so the runs are reproducible anyway.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pydicom
import pytest
from pydicom.data import get_testdata_file
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.sequence import Sequence
from pydicom.uid import ExplicitVRLittleEndian, generate_uid

from pneumri.cli import main
from pneumri.errors import InputError
from pneumri.mri import (
    Circle,
    Rect,
    load_regions,
    parse_region,
    read_image,
    snr_difference,
    snr_loss,
    snr_single,
    write_report,
)

REPO = Path(__file__).resolve().parents[2]
EXAMPLE_ROIS = REPO / "examples" / "mri_rois.toml"

SIZE = 256
SPACING_MM = 0.8
RADIUS_PX = 80.0
AMPLITUDE = 800.0
SIGMA = 20.0
TRUE_SNR = AMPLITUDE / SIGMA  # 40
SIGNAL_PX = Circle(128, 128, 70, name="signal")
NOISE_PX = Rect(0, 0, 256, 40, name="noise")
SIGNAL_ARG = "circle:128,128,70"
NOISE_ARG = "0,0,256,40"

MR_IMAGE_STORAGE = "1.2.840.10008.5.1.4.1.1.4"
ENHANCED_MR_STORAGE = "1.2.840.10008.5.1.4.1.1.4.1"


# --------------------------------------------------------------------------- synthetic data


def magnitude_phantom(seed: int, *, size: int = SIZE, sigma: float = SIGMA,
                      amplitude: float = AMPLITUDE, radius: float = RADIUS_PX,
                      coils: int = 1) -> np.ndarray:
    """|A + noise| with a disc phantom; `coils` > 1 gives a root-sum-of-squares
    combination of that many channels (each with signal A / sqrt(coils))."""
    rng = np.random.default_rng(seed)
    yc, xc = np.mgrid[0:size, 0:size] + 0.5
    a = np.where((xc - size / 2) ** 2 + (yc - size / 2) ** 2 <= radius**2, amplitude, 0.0)
    total = np.zeros((size, size))
    for _ in range(coils):
        re = a / math.sqrt(coils) + rng.normal(0.0, sigma, a.shape)
        im = rng.normal(0.0, sigma, a.shape)
        total += re * re + im * im
    return np.sqrt(total)


def _save(ds: Dataset, path: Path) -> Path:
    if int(pydicom.__version__.split(".")[0]) >= 3:
        ds.save_as(path, enforce_file_format=True)
    else:  # pragma: no cover - pydicom 2.x
        ds.is_little_endian, ds.is_implicit_VR = True, False
        ds.save_as(path, write_like_original=False)
    return path


def write_mr(path: Path, frames: np.ndarray, *, spacing_mm=(SPACING_MM, SPACING_MM),
             slope: float = 0.5, intercept: float = -100.0, instance: int = 1,
             series_uid: str | None = None, pixel_data: bool = True, **attrs) -> Path:
    """Write frames (2-D or frames x rows x columns, physical values) as an MR image."""
    frames = np.asarray(frames, dtype=float)
    if frames.ndim == 2:
        frames = frames[np.newaxis]
    raw = np.round((frames - intercept) / slope)
    assert raw.min() >= 0 and raw.max() <= 65535
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = MR_IMAGE_STORAGE
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = MR_IMAGE_STORAGE
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID = "1.2.826.0.1.3680043.8.498.1"
    ds.SeriesInstanceUID = series_uid or "1.2.826.0.1.3680043.8.498.2"
    ds.Modality = "MR"
    ds.Manufacturer = "pneumri-test"
    ds.ImageType = ["ORIGINAL", "PRIMARY", "M", "ND"]
    ds.InstanceNumber = instance
    ds.Rows, ds.Columns = frames.shape[1], frames.shape[2]
    if frames.shape[0] > 1:
        ds.NumberOfFrames = frames.shape[0]
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    if spacing_mm is not None:
        ds.PixelSpacing = [f"{spacing_mm[0]:g}", f"{spacing_mm[1]:g}"]
    ds.RescaleSlope = f"{slope:g}"
    ds.RescaleIntercept = f"{intercept:g}"
    for k, v in attrs.items():
        setattr(ds, k, v)
    if pixel_data:
        ds.PixelData = raw.astype("<u2").tobytes()
    return _save(ds, path)


def independent_pixels(path: Path) -> np.ndarray:
    """Physical pixel values read with pydicom alone (stored value * slope + intercept)."""
    ds = pydicom.dcmread(path)
    arr = ds.pixel_array.astype(float)
    return arr * float(ds.get("RescaleSlope", 1)) + float(ds.get("RescaleIntercept", 0))


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    d = tmp_path_factory.mktemp("mri")
    files = {
        "base": write_mr(d / "base.dcm", magnitude_phantom(1)),
        "repeat": write_mr(d / "repeat.dcm", magnitude_phantom(2)),
        # 25 % more noise: SNR 32, a 20 % loss
        "noisy": write_mr(d / "noisy.dcm", magnitude_phantom(3, sigma=1.25 * SIGMA)),
        # 5 % more noise: a 4.8 % loss
        "slight": write_mr(d / "slight.dcm", magnitude_phantom(4, sigma=1.05 * SIGMA)),
        "small": write_mr(d / "small.dcm", magnitude_phantom(5, size=128, radius=40)),
    }
    return d, files


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


# --------------------------------------------------------------------------- SNR recovery


def _rel_err(x: float) -> float:
    return abs(x / TRUE_SNR - 1.0)


def test_single_sd_recovers_true_snr(synth):
    _, f = synth
    res = snr_single(read_image(f["base"]), SIGNAL_PX, NOISE_PX)
    assert res.method == "single-sd"
    assert res.noise_pixels == 256 * 40
    assert _rel_err(res.snr) < 0.03, res.snr
    assert abs(res.noise_sd / SIGMA - 1) < 0.03
    assert abs(res.snr - res.signal_mean / res.noise_sd) < 1e-9
    # the standard error agrees with the expected 0.74/sqrt(n) of the SD
    assert res.snr_se / res.snr == pytest.approx(0.74 / math.sqrt(res.noise_pixels), rel=0.15)
    assert res.warnings == ()


def test_single_mean_recovers_true_snr(synth):
    _, f = synth
    res = snr_single(read_image(f["base"]), SIGNAL_PX, NOISE_PX, noise_estimate="mean")
    assert res.method == "single-mean"
    assert _rel_err(res.snr) < 0.03, res.snr
    assert res.warnings == ()


def test_difference_recovers_true_snr(synth):
    _, f = synth
    res = snr_difference(read_image(f["base"]), read_image(f["repeat"]), SIGNAL_PX)
    assert res.method == "difference"
    assert res.noise_pixels == res.signal_pixels > 15000
    assert _rel_err(res.snr) < 0.03, res.snr
    assert res.warnings == ()


def test_mm_circle_matches_pixel_circle(synth):
    _, f = synth
    img = read_image(f["base"])
    mm_signal = Circle(128 * SPACING_MM, 128 * SPACING_MM, 70 * SPACING_MM, units="mm")
    mm_noise = Rect(0, 0, 256 * SPACING_MM, 40 * SPACING_MM, units="mm")
    assert np.array_equal(mm_signal.mask(img.shape, img.pixel_spacing_m),
                          SIGNAL_PX.mask(img.shape))
    assert np.array_equal(mm_noise.mask(img.shape, img.pixel_spacing_m), NOISE_PX.mask(img.shape))
    res = snr_single(img, mm_signal, mm_noise)
    assert _rel_err(res.snr) < 0.03


def test_mm_circle_on_anisotropic_pixels_is_an_ellipse():
    # 0.5 mm rows, 1.0 mm columns: a 10 mm circle spans 10 columns and 20 rows each way.
    c = Circle(32, 16, 10, units="mm")
    m = c.mask((64, 64), (0.5e-3, 1.0e-3))
    rows = np.nonzero(m.any(axis=1))[0]
    cols = np.nonzero(m.any(axis=0))[0]
    assert (cols.min(), cols.max()) == (22, 41)
    assert (rows.min(), rows.max()) == (12, 51)
    assert m.sum() == pytest.approx(math.pi * 10 * 20, rel=0.02)


def test_rect_pixel_convention():
    m = Rect(10, 20, 30, 25).mask((64, 48))
    expected = np.zeros((64, 48), bool)
    expected[20:25, 10:30] = True
    assert np.array_equal(m, expected)


# --------------------------------------------------------------------------- warnings


def test_warning_zero_filled_background(synth):
    _, f = synth
    img = read_image(f["base"]).frame(0).copy()
    img[:20, :] = 0.0  # half of the background region masked to zero
    res = snr_single(img, SIGNAL_PX, NOISE_PX)
    codes = [w.split(":")[0] for w in res.warnings]
    assert "background-clipped" in codes


def test_warning_zero_background_sd_is_an_error(synth):
    _, f = synth
    img = read_image(f["base"]).frame(0).copy()
    img[:40, :] = 0.0
    with pytest.raises(InputError, match="zero standard deviation"):
        snr_single(img, SIGNAL_PX, NOISE_PX)


def test_warning_few_pixels_and_touching(synth):
    _, f = synth
    img = read_image(f["base"])
    res = snr_single(img, SIGNAL_PX, Rect(0, 0, 8, 8))
    assert any(w.startswith("few-pixels: the background region has 64 pixels") for w in res.warnings)
    # a background rectangle on the phantom, overlapping the signal circle
    res = snr_single(img, SIGNAL_PX, Rect(150, 120, 220, 140))
    codes = {w.split(":")[0] for w in res.warnings}
    assert {"regions-touch", "background-signal", "not-rayleigh"} <= codes
    # adjacent (sharing an edge) counts as touching too
    res = snr_single(img, Rect(100, 100, 150, 150), Rect(150, 100, 160, 150))
    assert any(w.startswith("regions-touch: the background region touches") for w in res.warnings)


def test_warning_multichannel_background_is_not_rayleigh(tmp_path):
    # Root-sum-of-squares of 8 channels: the background is chi-distributed and
    # the Rayleigh factor is wrong; the image statistics alone reveal it.
    p = write_mr(tmp_path / "sos.dcm", magnitude_phantom(7, coils=8))
    res = snr_single(read_image(p), SIGNAL_PX, NOISE_PX)
    assert any(w.startswith("not-rayleigh") for w in res.warnings)


def test_warning_header_parallel_and_multicoil(tmp_path):
    coil = Dataset()
    coil.ReceiveCoilName = "HEAD_32"
    coil.ReceiveCoilType = "MULTICOIL"
    p = write_mr(tmp_path / "pi.dcm", magnitude_phantom(8), ParallelAcquisition="YES",
                 ParallelAcquisitionTechnique="GRAPPA", MRReceiveCoilSequence=Sequence([coil]))
    img = read_image(p)
    assert "GRAPPA" in img.acquisition.parallel_imaging
    assert "MULTICOIL" in img.acquisition.multichannel
    codes = {w.split(":")[0] for w in snr_single(img, SIGNAL_PX, NOISE_PX).warnings}
    assert {"parallel-imaging", "multichannel"} <= codes
    # the difference method does not rely on a Rayleigh background: no such warning
    p2 = write_mr(tmp_path / "pi2.dcm", magnitude_phantom(18), ParallelAcquisition="YES")
    assert snr_difference(img, read_image(p2), SIGNAL_PX).warnings == ()


def test_warning_phase_image(tmp_path):
    p = write_mr(tmp_path / "ph.dcm", magnitude_phantom(9), ImageType=["ORIGINAL", "PRIMARY", "P", "ND"])
    res = snr_single(read_image(p), SIGNAL_PX, NOISE_PX)
    assert any(w.startswith("not-magnitude: the header says this is a PHASE image") for w in res.warnings)


def test_warning_difference_drift(synth):
    _, f = synth
    a = read_image(f["base"]).frame(0)
    b = read_image(f["repeat"]).frame(0) * 1.05
    res = snr_difference(a, b, SIGNAL_PX)
    assert any(w.startswith("signal-drift") for w in res.warnings)


# --------------------------------------------------------------------------- SNR loss


def test_snr_loss_formula_and_threshold():
    loss = snr_loss(65.58, 64.42)
    assert loss.loss_pct == pytest.approx((65.58 - 64.42) / 65.58 * 100)
    assert loss.passed and loss.threshold_pct == 10.0
    assert not snr_loss(65.58, 20.17).passed
    assert snr_loss(50, 45, threshold_pct=10).passed  # exactly 10 % passes
    assert not snr_loss(50, 45, threshold_pct=9.9).passed
    assert snr_loss(50, 55).loss_pct == pytest.approx(-10.0) and snr_loss(50, 55).passed
    with pytest.raises(InputError, match="baseline SNR"):
        snr_loss(0.0, 10.0)
    with pytest.raises(InputError, match="^threshold_pct: got -1; allowed: 0 to 100") as info:
        snr_loss(10.0, 10.0, threshold_pct=-1)
    assert info.value.field == "threshold_pct"


def test_snr_loss_from_results(synth):
    _, f = synth
    base = snr_single(read_image(f["base"]), SIGNAL_PX, NOISE_PX)
    noisy = snr_single(read_image(f["noisy"]), SIGNAL_PX, NOISE_PX)
    loss = snr_loss(base, noisy)
    assert loss.loss_pct == pytest.approx(20.0, abs=3.0)
    assert not loss.passed
    assert 0 < loss.loss_se_pct < 2.0
    assert set(loss.to_dict()) >= {"baseline_snr", "snr", "loss_pct", "threshold_pct", "passed"}


# --------------------------------------------------------------------------- reading


def _bundled(name: str) -> Path:
    p = get_testdata_file(name, download=False)
    if p is None:  # pragma: no cover - depends on the pydicom wheel
        pytest.skip(f"{name} is not bundled with this pydicom")
    return Path(p)


@pytest.mark.parametrize("name", ["MR_small.dcm", "MR_small_bigendian.dcm", "MR_small_RLE.dcm"])
def test_bundled_mr_small(name):
    p = _bundled(name)
    ds = pydicom.dcmread(p)
    img = read_image(p)
    assert img.shape == (int(ds.Rows), int(ds.Columns)) == (64, 64)
    assert img.n_frames == 1
    assert img.pixel_spacing_mm == pytest.approx([float(v) for v in ds.PixelSpacing])
    assert img.acquisition.modality == "MR"
    # every encoding of MR_small decodes to the same pixels as the plain file
    ref = pydicom.dcmread(_bundled("MR_small.dcm")).pixel_array.astype(float)
    assert np.array_equal(img.frame(0), ref)


def test_bundled_non_square_mr_keeps_rows_and_columns():
    p = _bundled("examples_overlay.dcm")
    ds = pydicom.dcmread(p, stop_before_pixels=True)
    img = read_image(p)
    assert img.shape == (int(ds.Rows), int(ds.Columns)) == (300, 484)
    assert img.pixel_spacing_m == pytest.approx([float(v) * 1e-3 for v in ds.PixelSpacing])


@pytest.mark.parametrize("name", ["CT_small.dcm", "6154"])
def test_bundled_rescale_is_applied(name):
    # CT_small: slope 1, intercept -1024; 6154 (a CR image): slope 0.684, intercept 200
    p = _bundled(name)
    ds = pydicom.dcmread(p)
    slope, intercept = float(ds.RescaleSlope), float(ds.RescaleIntercept)
    assert (slope, intercept) != (1.0, 0.0)
    img = read_image(p)
    np.testing.assert_allclose(img.frame(0), ds.pixel_array * slope + intercept)


def test_bundled_series_folder_sorted_by_instance_number():
    folder = _bundled("4467").parent  # dicomdirtests/98892003/MR700: 7 MR slices
    by_number = sorted((int(pydicom.dcmread(p).InstanceNumber), p) for p in folder.iterdir())
    img = read_image(folder)
    assert img.n_frames == len(by_number) == 7
    assert list(img.instance_numbers) == [n for n, _ in by_number]
    assert [Path(f).name for f in img.files] == [p.name for _, p in by_number]
    for k, (_, p) in enumerate(by_number):
        assert np.array_equal(img.frame(k), pydicom.dcmread(p).pixel_array.astype(float))


@pytest.mark.filterwarnings("ignore:Invalid value for VR UI")
def test_bundled_multiframe():
    p = _bundled("rtdose.dcm")  # the wheel's grey-level multi-frame image (no MR one ships)
    ds = pydicom.dcmread(p)
    img = read_image(p)
    assert img.n_frames == int(ds.NumberOfFrames) == 15
    assert img.shape == (int(ds.Rows), int(ds.Columns))
    assert np.array_equal(img.pixels, ds.pixel_array.astype(float))
    with pytest.raises(InputError, match="frame 15 does not exist"):
        img.frame(15)


def test_synthetic_rescale_and_spacing(synth):
    _, f = synth
    img = read_image(f["base"])
    np.testing.assert_allclose(img.frame(0), independent_pixels(f["base"]))
    assert img.pixel_spacing_mm == pytest.approx((SPACING_MM, SPACING_MM))
    raw = pydicom.dcmread(f["base"]).pixel_array
    assert not np.allclose(img.frame(0), raw)  # the rescale did something


def test_synthetic_multiframe_classic(tmp_path):
    frames = np.stack([magnitude_phantom(s, size=64, radius=20) for s in (10, 11, 12)])
    p = write_mr(tmp_path / "mf.dcm", frames)
    img = read_image(p)
    assert img.n_frames == 3
    np.testing.assert_allclose(img.pixels, independent_pixels(p))
    np.testing.assert_allclose(img.frame(2), frames[2], atol=0.25)


def test_synthetic_enhanced_mr_functional_groups(tmp_path):
    frames = np.stack([magnitude_phantom(s, size=64, radius=20) for s in (13, 14)])
    p = write_mr(tmp_path / "enh.dcm", frames, slope=1.0, intercept=0.0, spacing_mm=None)
    ds = pydicom.dcmread(p)
    del ds.RescaleSlope, ds.RescaleIntercept
    ds.SOPClassUID = ENHANCED_MR_STORAGE
    ds.file_meta.MediaStorageSOPClassUID = ENHANCED_MR_STORAGE
    measures, modifier = Dataset(), Dataset()
    measures.PixelSpacing = ["0.5", "0.75"]
    modifier.ParallelAcquisition = "YES"
    modifier.ParallelReductionFactorInPlane = 2.0
    shared = Dataset()
    shared.PixelMeasuresSequence = Sequence([measures])
    shared.MRModifierSequence = Sequence([modifier])
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    per_frame = []
    for slope, intercept in ((2.0, 0.0), (0.5, 10.0)):
        t = Dataset()
        t.RescaleSlope, t.RescaleIntercept, t.RescaleType = f"{slope:g}", f"{intercept:g}", "US"
        item = Dataset()
        item.PixelValueTransformationSequence = Sequence([t])
        per_frame.append(item)
    ds.PerFrameFunctionalGroupsSequence = Sequence(per_frame)
    _save(ds, p)

    raw = pydicom.dcmread(p).pixel_array.astype(float)
    img = read_image(p)
    assert img.pixel_spacing_mm == pytest.approx((0.5, 0.75))
    np.testing.assert_allclose(img.frame(0), raw[0] * 2.0)
    np.testing.assert_allclose(img.frame(1), raw[1] * 0.5 + 10.0)
    assert "Parallel Acquisition = YES" in img.acquisition.parallel_imaging
    assert "in-plane reduction factor 2" in img.acquisition.parallel_imaging


def test_synthetic_series_folder(tmp_path):
    series = tmp_path / "series"
    series.mkdir()
    frames = [magnitude_phantom(s, size=32, radius=8) for s in range(20, 24)]
    for k, n in enumerate([3, 1, 4, 2]):  # file names in a different order
        write_mr(series / f"im{k}.dcm", frames[k], instance=n)
    (series / "README.txt").write_text("not DICOM")
    img = read_image(series)
    assert list(img.instance_numbers) == [1, 2, 3, 4]
    np.testing.assert_allclose(img.frame(0), independent_pixels(series / "im1.dcm"))
    np.testing.assert_allclose(img.frame(3), independent_pixels(series / "im2.dcm"))
    write_mr(series / "other.dcm", frames[0], instance=9, series_uid="1.2.3.4")
    with pytest.raises(InputError, match="2 series"):
        read_image(series)


# --------------------------------------------------------------------------- regions


def test_example_rois_file_works_on_the_phantom(synth):
    _, f = synth
    rs = load_regions(EXAMPLE_ROIS)
    assert (rs.signal, rs.noise) == ("phantom", "air")
    assert set(rs.regions) == {"phantom", "air", "needle_tip"}
    res = snr_single(read_image(f["base"]), rs.signal_region, rs.noise_region)
    assert _rel_err(res.snr) < 0.03
    assert res.noise_pixels == 256 * 40


@pytest.mark.parametrize("text, message", [
    ('units = "cm"\n[regions.signal]\nshape="rect"\nx0=0\ny0=0\nx1=1\ny1=1\n', "units 'cm'"),
    ('[regions.signal]\nshape="square"\n', "shape = 'square'"),
    ('[regions.signal]\nshape="circle"\ncx=1\ncy=1\n', "missing r"),
    ('[regions.signal]\nshape="circle"\ncx=1\ncy=1\nr=2\nradius=3\n', "unknown key"),
    ('[regions.signal]\nshape="rect"\nx0=5\ny0=0\nx1=1\ny1=1\n', "x1 > x0"),
    ('[regions.signal\n', "not valid TOML"),
])
def test_bad_roi_files(tmp_path, text, message):
    p = tmp_path / "rois.toml"
    p.write_text(text)
    with pytest.raises(InputError, match=message):
        load_regions(p)


def test_parse_region():
    assert parse_region("1,2,3,4") == Rect(1, 2, 3, 4)
    assert parse_region("rect: 1, 2, 3, 4", units="mm").units == "mm"
    assert parse_region("circle:5,6,2.5") == Circle(5, 6, 2.5)
    for bad in ("1,2,3", "circle:1,2", "a,b,c,d", "ellipse:1,2,3"):
        with pytest.raises(InputError, match="--signal-roi: .* is not a region"):
            parse_region(bad, source="--signal-roi")


def test_mm_region_needs_pixel_spacing(tmp_path):
    p = write_mr(tmp_path / "nospacing.dcm", magnitude_phantom(30, size=64, radius=20),
                 spacing_mm=None)
    img = read_image(p)
    assert img.pixel_spacing_m is None
    with pytest.raises(InputError, match="is in mm but the image has no Pixel Spacing"):
        snr_single(img, Circle(25.6, 25.6, 8, units="mm", source="--signal-roi"), Rect(0, 0, 64, 8))


def test_region_outside_image_message():
    with pytest.raises(InputError) as exc:
        Rect(10, 10, 300, 40, source="--signal-roi").mask((256, 256))
    assert str(exc.value).startswith(
        "--signal-roi: region x0=10,y0=10,x1=300,y1=40 lies outside the 256x256 image")


# --------------------------------------------------------------------------- CLI


def test_cli_snr_json(synth, capsys):
    _, f = synth
    code, out, _ = _run(["mri", "snr", f["base"], "--signal-roi", SIGNAL_ARG,
                         "--noise-roi", NOISE_ARG, "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    assert {"snr", "method", "signal_mean", "noise_sd", "signal_pixels", "noise_pixels",
            "warnings"} <= set(d)
    assert d["method"] == "single-sd" and d["noise_pixels"] == 10240
    assert _rel_err(d["snr"]) < 0.03


def test_cli_snr_text_mm_and_mean(synth, capsys):
    _, f = synth
    code, out, _ = _run(["mri", "snr", f["base"], "--units", "mm",
                         "--signal-roi", "circle:102.4,102.4,56", "--noise-roi", "0,0,204.8,32",
                         "--noise-estimate", "mean"], capsys)
    assert code == 0
    assert out.startswith("SNR ") and "single-mean" in out and "10240 px" in out
    assert _rel_err(float(out.split()[1])) < 0.03


def test_cli_difference_subprocess(synth):
    _, f = synth
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO / "python")] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    proc = subprocess.run(
        [sys.executable, "-m", "pneumri", "mri", "snr", str(f["base"]), str(f["repeat"]),
         "--method", "difference", "--signal-roi", SIGNAL_ARG, "--json"],
        capture_output=True, text=True, env=env, timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["method"] == "difference" and _rel_err(d["snr"]) < 0.03


def test_cli_errors_exit_2(synth, tmp_path, capsys):
    _, f = synth
    roi = ["--signal-roi", SIGNAL_ARG, "--noise-roi", NOISE_ARG]
    header_only = write_mr(tmp_path / "nopix.dcm", np.zeros((16, 16)), pixel_data=False)
    text_file = tmp_path / "notes.dcm"
    text_file.write_text("not a DICOM file")
    cases = [
        (["mri", "snr", f["base"], "--signal-roi", "10,10,300,40", "--noise-roi", NOISE_ARG],
         "--signal-roi: region x0=10,y0=10,x1=300,y1=40 lies outside the 256x256 image"),
        (["mri", "snr", _bundled("rtplan.dcm"), *roi], r"is not an image \(RT Plan Storage"),
        (["mri", "snr", header_only, *roi], "no pixel data"),
        (["mri", "snr", text_file, *roi], "is not a DICOM file"),
        (["mri", "snr", _bundled("MR_truncated.dcm"), *roi], "could not be decoded"),
        (["mri", "snr", f["base"], f["small"], "--method", "difference", "--signal-roi", "0,0,10,10"],
         "IMAGE2: .* is 128x128 but IMAGE .* is 256x256"),
        (["mri", "snr", f["base"], f["repeat"], *roi], "IMAGE2: .* --method single uses one image"),
        (["mri", "snr", f["base"], "--method", "difference", "--signal-roi", SIGNAL_ARG],
         "IMAGE2: --method difference needs a second"),
        (["mri", "snr", f["base"], "--signal-roi", SIGNAL_ARG], "--noise-roi: the single method needs"),
        (["mri", "snr", f["base"], "--signal-roi", "1,2,3", "--noise-roi", NOISE_ARG],
         "--signal-roi: '1,2,3' is not a region"),
        (["mri", "snr", tmp_path / "missing.dcm", *roi], "does not exist"),
        (["mri", "snr", f["base"], f["base"], "--method", "difference", "--signal-roi", SIGNAL_ARG],
         "IMAGE2: .* is identical to IMAGE"),
        (["mri", "snr", f["base"], *roi, "--frame", "3"],
         r"--frame: frame 3 does not exist in .*, which has 1 frame \(allowed 0..0\)"),
        (["mri", "snr", f["base"], *roi, "--units", "mm", "--signal-roi", "0,0,300,10"],
         "lies outside the 256x256 image \\(x 0..204.8, y 0..204.8 mm\\)"),
    ]
    import re
    for argv, message in cases:
        code, out, err = _run(argv, capsys)
        assert code == 2, (argv, err)
        assert re.search(message, err), (message, err)
        assert err.startswith("pneumri: error: ") and err.count("\n") == 1, err


def test_cli_error_subprocess(synth):
    _, f = synth
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO / "python")] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    proc = subprocess.run(
        [sys.executable, "-m", "pneumri", "mri", "snr", str(f["base"]), "--signal-roi",
         "10,10,300,40", "--noise-roi", NOISE_ARG],
        capture_output=True, text=True, env=env, timeout=60,
    )
    assert proc.returncode == 2
    assert "lies outside the 256x256 image" in proc.stderr


# --------------------------------------------------------------------------- report


def test_report(synth, tmp_path, capsys):
    _, f = synth
    out = tmp_path / "report"
    code, stdout, _ = _run(["mri", "report", "--baseline", f["base"], f["slight"], f["noisy"],
                            "--rois", EXAMPLE_ROIS, "--out", out], capsys)
    assert code == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [".pneumri-manifest.json", "base.png", "noisy.png", "slight.png", "snr_report.csv", "snr_report.md"]
    import pandas as pd

    table = pd.read_csv(out / "snr_report.csv")
    assert list(table["label"]) == ["base", "slight", "noisy"]
    assert list(table["role"]) == ["baseline", "condition", "condition"]
    snr = table.set_index("label")["snr"]
    assert _rel_err(snr["base"]) < 0.03
    loss = table.set_index("label")["loss_pct"]
    assert loss["slight"] == pytest.approx((snr["base"] - snr["slight"]) / snr["base"] * 100)
    assert loss["noisy"] == pytest.approx(20.0, abs=3.0)
    assert list(table["passed"].iloc[1:]) == [True, False]
    md = (out / "snr_report.md").read_text()
    assert "| [noisy](noisy.png) | condition |" in md and "**FAIL**" in md
    assert (out / "base.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # --strict turns a failed condition into exit code 1
    code, _, _ = _run(["mri", "report", "--baseline", f["base"], f["noisy"], "--rois",
                       EXAMPLE_ROIS, "--out", tmp_path / "strict", "--strict"], capsys)
    assert code == 1


def test_report_failure_leaves_nothing(synth, tmp_path, capsys):
    _, f = synth
    out = tmp_path / "out"
    # the 128x128 image is too small for the regions of the example file: the
    # baseline PNG is already written when the second image fails
    code, _, err = _run(["mri", "report", "--baseline", f["base"], f["slight"], f["small"],
                         "--rois", EXAMPLE_ROIS, "--out", out], capsys)
    assert code == 2
    assert "lies outside the 128x128 image" in err
    assert list(tmp_path.iterdir()) == []


def test_report_api(synth, tmp_path):
    _, f = synth
    rs = load_regions(EXAMPLE_ROIS)
    rep = write_report(f["base"], [f["repeat"]], rs, tmp_path / "r", labels=["static", "moving"],
                       threshold_pct=5.0)
    assert [r.label for r in rep.rows] == ["static", "moving"]
    assert rep.all_passed
    assert abs(rep.rows[1].loss.loss_pct) < 3.0
    assert rep.to_dict()["rows"][1]["passed"] is True
