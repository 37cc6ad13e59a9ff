"""Write the synthetic example inputs the README uses, into examples/ (or a folder given).

    .venv/bin/python examples/make_examples.py [OUT_DIR]

Every file is seeded, so a run reproduces the committed files byte for byte
(tests/python/test_readme.py checks that). What each file is and why its
numbers are what they are:

* ``loading.csv`` (``pneumri force fit``): the fiber-optic sensor frame's
  hysteresis, the Prandtl-Ishlinskii model of the rig's ``[force_sensor]``
  (thresholds 0-0.4 N, weights 0.7-0.05, rigs/desai2011.toml), driven by a
  needle-insertion-like loading history of 0-0.65 N (the insertion profile's
  peak force) with cycles of varying amplitude, plus the sensor's 2 mN Gaussian
  reading noise. Columns ``input`` (true force [N]) and ``output`` (reading [N]).
* ``calibration.csv`` (``pneumri force calibrate``): a 3-axis sensor with 4
  optical channels: per axis a PI frame model (the same shape as above, scaled
  for the lateral axes) from the known load to the frame deflection, a fixed
  full-rank 4 x 3 mixing into the channels [V], offsets and 1 mV channel noise.
* ``image.dcm``, ``still.dcm``, ``moving.dcm``, ``scanning.dcm`` (``pneumri
  mri``): magnitude MR images |A + n_re + i n_im| of a round phantom (radius
  64 mm in a 204.8 mm field of view, 128 x 128 pixels of 1.6 mm, so
  ``examples/mri_rois.toml``'s regions in mm fit), signal A = 800 and Gaussian
  noise sigma per channel chosen so that the true SNR A / sigma is the paper's
  Fig. 7(a)-(c) values (Sec. VI-A): still 65.58, moving 66.77, scanning 64.42;
  ``image.dcm`` is another still image (SNR 65.58, another noise seed).

* ``fig2_step.csv`` (``pneumri identify fit --component valve+line``): a Fig. 2
  style step of the valve and the 9 m line, the paper's eq. (1) and eq. (5)
  (valve 50 rad/s, 0.8; line 32 rad/s, 0.25, 26.5 ms) in closed form, a 10 kPa
  step of the valve command from the nominal 275.8 kPa at 50 ms, sampled at
  1 kHz, with 0.3 kPa of Gaussian pressure-sensor noise. Columns ``t_s``,
  ``input_kpa`` (valve command), ``output_kpa`` (chamber pressure).

The hand-written inputs (``steps.csv``, ``staircase.toml``, ``my_smc.toml``,
``mri_rois.toml``, the Foxglove layout) are not generated.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: the rig's [force_sensor] frame model (rigs/desai2011.toml)
SENSOR_THRESHOLDS_N = [0.0, 0.05, 0.1, 0.2, 0.4]
SENSOR_WEIGHTS = [0.7, 0.1, 0.1, 0.1, 0.05]
SENSOR_NOISE_N = 0.002
#: loading history: up to the insertion profile's peak force [N]
PEAK_FORCE_N = 0.65

#: MR phantom geometry: 128 x 128 pixels of 1.6 mm (204.8 mm field of view), disc radius 64 mm
MR_SIZE = 128
MR_SPACING_MM = 1.6
MR_RADIUS_MM = 64.0
MR_AMPLITUDE = 800.0
#: true SNR of each image: the paper's Fig. 7(a)-(c) (Sec. VI-A)
MR_SNR = {"still": 65.58, "moving": 66.77, "scanning": 64.42, "image": 65.58}
MR_SEED = {"still": 11, "moving": 12, "scanning": 13, "image": 14}


def loading_history(n: int, seed: int) -> np.ndarray:
    """0 -> peak -> 0 loading cycles of varying amplitude (the reversals make the hysteresis visible)."""
    rng = np.random.default_rng(seed)
    amplitudes = PEAK_FORCE_N * np.concatenate([[1.0], rng.uniform(0.3, 1.0, 5)])
    per = n // len(amplitudes)
    phase = np.linspace(0.0, 2.0 * math.pi, per, endpoint=False)
    x = np.concatenate([a * 0.5 * (1.0 - np.cos(phase)) for a in amplitudes])
    return np.concatenate([x, np.zeros(n - len(x))])


def write_loading(out: Path) -> None:
    import pandas as pd

    from pneumri.force import PrandtlIshlinskii

    x = loading_history(600, seed=1)
    frame = PrandtlIshlinskii(SENSOR_THRESHOLDS_N, SENSOR_WEIGHTS, initial_state="zero")
    y = frame.apply(x) + np.random.default_rng(2).normal(0.0, SENSOR_NOISE_N, len(x))
    pd.DataFrame({"t_s": np.arange(len(x)) * 0.05, "input": x, "output": y}).to_csv(
        out / "loading.csv", index=False, float_format="%.6f")


def write_calibration(out: Path) -> None:
    import pandas as pd

    from pneumri.force import PrandtlIshlinskii

    n = 600
    rng = np.random.default_rng(3)
    # independent loads per axis (different cycle lengths so no axis is a combination of the others)
    t = np.arange(n)
    loads = np.column_stack([
        0.3 * np.sin(2 * math.pi * t / 97) * np.sin(2 * math.pi * t / 601),
        0.3 * np.sin(2 * math.pi * t / 71 + 1.0) * np.cos(2 * math.pi * t / 433),
        PEAK_FORCE_N * 0.5 * (1 - np.cos(2 * math.pi * t / 151)) * (0.6 + 0.4 * np.sin(2 * math.pi * t / 523)),
    ])
    frame = np.column_stack([
        PrandtlIshlinskii(SENSOR_THRESHOLDS_N, SENSOR_WEIGHTS, initial_state="zero").apply(loads[:, a])
        for a in range(3)])
    mixing_v_per_n = np.array([[0.9, 0.1, 0.3], [-0.2, 0.8, 0.3], [-0.5, -0.6, 0.4], [0.1, -0.1, 0.9]])
    offsets_v = np.array([1.2, 0.9, 1.5, 1.1])
    v = frame @ mixing_v_per_n.T + offsets_v + rng.normal(0.0, 1e-3, (n, 4))
    df = pd.DataFrame(v, columns=[f"ch{i}_v" for i in range(4)])
    df.insert(0, "t_s", t * 0.05)
    for a, name in enumerate(["fx_n", "fy_n", "fz_n"]):
        df[name] = loads[:, a]
    df.to_csv(out / "calibration.csv", index=False, float_format="%.6f")


def phantom(name: str) -> np.ndarray:
    sigma = MR_AMPLITUDE / MR_SNR[name]
    rng = np.random.default_rng(MR_SEED[name])
    centre = MR_SIZE * MR_SPACING_MM / 2
    yc, xc = (np.mgrid[0:MR_SIZE, 0:MR_SIZE] + 0.5) * MR_SPACING_MM
    a = np.where((xc - centre) ** 2 + (yc - centre) ** 2 <= MR_RADIUS_MM**2, MR_AMPLITUDE, 0.0)
    return np.hypot(a + rng.normal(0.0, sigma, a.shape), rng.normal(0.0, sigma, a.shape))


def write_dicom(path: Path, name: str) -> None:
    import pydicom
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian

    mr_image_storage = "1.2.840.10008.5.1.4.1.1.4"
    root = "1.2.826.0.1.3680043.8.498."  # pydicom's UID root; fixed suffixes keep the files reproducible
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = mr_image_storage
    meta.MediaStorageSOPInstanceUID = root + f"7915.{MR_SEED[name]}"
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = mr_image_storage
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID = root + "7915.1"
    ds.SeriesInstanceUID = root + "7915.2"
    ds.Modality = "MR"
    ds.Manufacturer = "pneumri examples (synthetic phantom)"
    ds.SeriesDescription = f"{name}: true SNR {MR_SNR[name]}"
    ds.ImageType = ["ORIGINAL", "PRIMARY", "M", "ND"]
    ds.InstanceNumber = MR_SEED[name]
    ds.Rows = ds.Columns = MR_SIZE
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.PixelSpacing = [f"{MR_SPACING_MM:g}", f"{MR_SPACING_MM:g}"]
    ds.RescaleSlope, ds.RescaleIntercept = "0.1", "0"  # 0.1 steps: quantisation adds < 0.01 % to the noise variance
    ds.PixelData = np.round(phantom(name) / 0.1).astype("<u2").tobytes()
    if int(pydicom.__version__.split(".")[0]) >= 3:
        ds.save_as(path, enforce_file_format=True)
    else:  # pragma: no cover - pydicom 2.x
        ds.is_little_endian, ds.is_implicit_VR = True, False
        ds.save_as(path, write_like_original=False)


#: Fig. 2 step: the paper's eqs. (1) and (5) and the nominal pressure (Sec. III)
FIG2 = {"valve_pole": 50.0, "valve_gain": 0.8, "line_pole": 32.0, "line_gain": 0.25, "delay_s": 0.0265}
FIG2_NOMINAL_KPA, FIG2_STEP_KPA, FIG2_T0_S, FIG2_NOISE_KPA = 275.8, 10.0, 0.05, 0.3


def write_fig2_step(out: Path) -> None:
    """Unit step of (g1 s + p1)/(s + p1) (g2 s + p2)/(s + p2) e^(-tau s) by partial fractions."""
    p1, g1, p2, g2, tau = (FIG2[k] for k in ("valve_pole", "valve_gain", "line_pole", "line_gain", "delay_s"))
    h = lambda s: (g1 * s + p1) * (g2 * s + p2)  # noqa: E731
    b = h(-p1) / ((-p1) * (p2 - p1))
    c = h(-p2) / ((-p2) * (p1 - p2))
    t = np.arange(400) * 1e-3
    tp = t - FIG2_T0_S - tau
    unit = np.where(tp >= 0.0, 1.0 + b * np.exp(-p1 * np.maximum(tp, 0.0)) + c * np.exp(-p2 * np.maximum(tp, 0.0)), 0.0)
    command = FIG2_NOMINAL_KPA + FIG2_STEP_KPA * (t >= FIG2_T0_S)
    chamber = FIG2_NOMINAL_KPA + FIG2_STEP_KPA * unit + np.random.default_rng(21).normal(0.0, FIG2_NOISE_KPA, t.size)
    lines = ["t_s,input_kpa,output_kpa"] + [f"{a:.3f},{u:.3f},{y:.4f}" for a, u, y in zip(t, command, chamber)]
    (out / "fig2_step.csv").write_text("\n".join(lines) + "\n")


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else HERE
    out.mkdir(parents=True, exist_ok=True)
    write_loading(out)
    write_calibration(out)
    write_fig2_step(out)
    for name in MR_SNR:
        write_dicom(out / f"{name}.dcm", name)
    print(f"wrote loading.csv, calibration.csv, fig2_step.csv, {', '.join(f'{n}.dcm' for n in MR_SNR)} -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
