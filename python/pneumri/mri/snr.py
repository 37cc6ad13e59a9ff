"""Signal-to-noise ratio of MR magnitude images, and SNR loss.

What "SNR" means here
---------------------
An MR magnitude image is ``M = |A + n_re + i n_im|`` where ``A`` is the true
signal and ``n_re``, ``n_im`` are independent Gaussian noise of standard
deviation ``sigma`` in each channel.  The SNR is ``A / sigma``.  Every method
below estimates ``sigma`` (reported as ``noise_sd``) and divides the mean of the
signal region (``signal_mean``) by it, so ``snr == signal_mean / noise_sd``.

* ``single-sd``: in air ``A = 0`` and ``M`` is Rayleigh distributed, whose SD is
  ``sqrt(2 - pi/2) sigma = 0.655 sigma``; so ``sigma = SD_bg / 0.655``.
* ``single-mean``: the Rayleigh mean is ``sqrt(pi/2) sigma = 1.253 sigma``; so
  ``sigma = mean_bg / 1.253``.
* ``difference`` (NEMA MS 1 difference method): two acquisitions with identical
  settings; in the signal region the difference image has SD ``sqrt(2) sigma``
  (for SNR above ~5 the Rician signal is nearly Gaussian with SD ``sigma``), so
  ``sigma = SD(M1 - M2) / sqrt(2)``; the signal is the mean of the two images
  in that region.  No background region is needed, and the estimate stays
  valid with parallel imaging or multi-channel combination, where the noise is
  not Rayleigh and varies across the image.

The signal mean of a magnitude image is biased upward by the noise,
``E[M] ~ A (1 + 1 / (2 SNR^2))``: 0.1 % at SNR 20, 2 % at SNR 5; it is not
corrected (a warning says when SNR < 5).

``snr_se`` is an approximate standard error from the sampling of the pixels,
assuming independent pixels (real images have correlated noise after filtering
or interpolation, so it is a lower bound).  For n independent pixels the
relative SE of a sample SD is ``sqrt((kurtosis - 1) / (4 n))``: ``1/sqrt(2n)``
for Gaussian noise, ``0.74/sqrt(n)`` for a Rayleigh background.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Union

import numpy as np

from pneumri.errors import FieldError, InputError
from pneumri.mri.io import AcquisitionInfo, MRImage
from pneumri.mri.regions import Region, touching

__all__ = [
    "RAYLEIGH_SD_FACTOR",
    "RAYLEIGH_MEAN_FACTOR",
    "METHODS",
    "SNRResult",
    "SNRLoss",
    "snr_single",
    "snr_difference",
    "snr_loss",
]

#: SD of a Rayleigh distribution over the SD of the underlying Gaussian, sqrt(2 - pi/2) = 0.655
RAYLEIGH_SD_FACTOR = math.sqrt(2.0 - math.pi / 2.0)
#: mean of a Rayleigh distribution over the SD of the underlying Gaussian, sqrt(pi/2) = 1.253
RAYLEIGH_MEAN_FACTOR = math.sqrt(math.pi / 2.0)
#: background mean over background SD for a Rayleigh distribution (1.913)
RAYLEIGH_MEAN_OVER_SD = RAYLEIGH_MEAN_FACTOR / RAYLEIGH_SD_FACTOR

#: method identifier -> description
METHODS = {
    "single-sd": "single image: signal mean / (background SD / 0.655), Rayleigh-corrected",
    "single-mean": "single image: signal mean / (background mean / 1.253), Rayleigh-corrected",
    "difference": "two images (NEMA difference): mean signal / (SD of the difference in the signal region / sqrt 2)",
}

#: fewer pixels than this in a region give a warning
DEFAULT_MIN_PIXELS = 100

ImageLike = Union[MRImage, np.ndarray]


@dataclass(frozen=True)
class SNRResult:
    """One SNR measurement.

    Attributes
    ----------
    snr :
        ``signal_mean / noise_sd``.
    method :
        "single-sd", "single-mean" or "difference" (see :data:`METHODS`).
    signal_mean :
        Mean of the signal region (of the mean of both images for "difference").
    noise_sd :
        The estimate of the Gaussian noise SD per channel, sigma.
    signal_pixels, noise_pixels :
        Pixel counts of the regions the two values come from (for "difference"
        the noise is measured in the signal region, so both are equal).
    noise_statistic, noise_statistic_name, noise_factor :
        The measured value (background SD, background mean, SD of the
        difference) and the factor it is divided by to give `noise_sd`.
    signal_sd :
        SD of the signal region (a uniformity check).
    snr_se :
        Approximate standard error of `snr` (independent pixels assumed).
    warnings :
        Broken assumptions, each "code: explanation".
    source :
        The image(s) and frame(s) measured.
    signal_region, noise_region :
        The regions as text.
    details :
        Method-specific values (the signal mean of each image, the background
        mean/SD ratio ...).
    """

    snr: float
    method: str
    signal_mean: float
    noise_sd: float
    signal_pixels: int
    noise_pixels: int
    noise_statistic: float
    noise_statistic_name: str
    noise_factor: float
    signal_sd: float
    snr_se: float
    warnings: tuple[str, ...] = ()
    source: str = ""
    signal_region: str = ""
    noise_region: str = ""
    details: Mapping[str, float | None] = field(default_factory=dict)

    @property
    def method_description(self) -> str:
        return METHODS[self.method]

    def to_dict(self) -> dict[str, Any]:
        return {
            "snr": self.snr,
            "method": self.method,
            "method_description": self.method_description,
            "signal_mean": self.signal_mean,
            "noise_sd": self.noise_sd,
            "signal_pixels": self.signal_pixels,
            "noise_pixels": self.noise_pixels,
            "noise_statistic": self.noise_statistic,
            "noise_statistic_name": self.noise_statistic_name,
            "noise_factor": self.noise_factor,
            "signal_sd": self.signal_sd,
            "snr_se": self.snr_se,
            "warnings": list(self.warnings),
            "source": self.source,
            "signal_region": self.signal_region,
            "noise_region": self.noise_region,
            "details": dict(self.details),
        }


# --------------------------------------------------------------------------- helpers


def _frame(image: ImageLike, frame: int, spacing_m, field_name: str):
    """(2-D array, spacing, acquisition info, source text) of one frame."""
    if isinstance(image, MRImage):
        frame_field = "frame2" if field_name == "IMAGE2" else "frame"
        return (image.frame(frame, field_name=frame_field), image.pixel_spacing_m,
                image.acquisition, f"{image.source}[frame {frame}]")
    arr = np.asarray(image, dtype=np.float64)
    if arr.ndim == 3:
        n = arr.shape[0]
        if not -n <= frame < n:
            raise InputError(f"{field_name}: frame {frame} does not exist in the array "
                             f"(allowed 0..{n - 1})")
        arr = arr[frame]
    if arr.ndim != 2:
        raise InputError(f"{field_name}: an image must be 2-D (rows, columns); got shape {arr.shape}")
    return arr, spacing_m, AcquisitionInfo(), "array"


def _values(arr: np.ndarray, region: Region, spacing_m) -> tuple[np.ndarray, np.ndarray]:
    m = region.mask(arr.shape, spacing_m)
    return arr[m], m


def _kurtosis(x: np.ndarray) -> float:
    d = x - x.mean()
    m2 = float(np.mean(d * d))
    return float(np.mean(d**4) / (m2 * m2)) if m2 > 0 else 3.0


def _rel_var_mean(x: np.ndarray) -> float:
    m = float(x.mean())
    return float(x.var(ddof=1) / (x.size * m * m)) if x.size > 1 and m != 0 else 0.0


def _rel_var_sd(x: np.ndarray) -> float:
    return max(_kurtosis(x) - 1.0, 0.0) / (4.0 * x.size)


def _few_pixels(n: int, what: str, min_pixels: int, rel_se_coeff: float) -> str | None:
    if n >= min_pixels:
        return None
    return (f"few-pixels: the {what} has {n} pixels (< {min_pixels}); "
            f"its estimate is uncertain by about +/-{100 * rel_se_coeff / math.sqrt(n):.0f} %")


def _clipped_low(x: np.ndarray, what: str) -> str | None:
    lo = float(x.min())
    frac = float(np.mean(x == lo))
    if frac > 0.05:
        return (f"background-clipped: {100 * frac:.0f} % of the {what} sits at its minimum "
                f"value {lo:g}: the background is zero-filled, masked or clipped, which biases "
                f"the noise estimate (use the difference method or another region)")
    return None


def _clipped_high(x: np.ndarray, what: str) -> str | None:
    hi = float(x.max())
    frac = float(np.mean(x == hi))
    if frac > 0.05 and x.size > 20:
        return (f"signal-clipped: {100 * frac:.0f} % of the {what} sits at its maximum value "
                f"{hi:g}: the signal is saturated or clipped")
    return None


def _low_snr(snr: float) -> str | None:
    if snr < 5.0:
        return (f"low-snr: SNR {snr:.2f} < 5: the magnitude signal is Rician, its mean is "
                f"biased upward by about {50 / max(snr, 0.5) ** 2:.0f} % or more and the "
                f"Gaussian approximations behind the noise estimate weaken")
    return None


# --------------------------------------------------------------------------- methods


def snr_single(
    image: ImageLike,
    signal: Region,
    noise: Region,
    *,
    frame: int = 0,
    noise_estimate: str = "sd",
    min_pixels: int = DEFAULT_MIN_PIXELS,
    pixel_spacing_m: tuple[float, float] | None = None,
) -> SNRResult:
    """SNR of one magnitude image from a signal region and a background (air) region.

    ``snr = mean(signal) / sigma`` with ``sigma = SD(background) / 0.655``
    (``noise_estimate="sd"``, method "single-sd") or ``sigma = mean(background) /
    1.253`` (``noise_estimate="mean"``, method "single-mean"); both factors are
    those of the Rayleigh distribution of a single-channel magnitude image in air.

    Parameters
    ----------
    image :
        An :class:`~pneumri.mri.io.MRImage`, or a 2-D (or frames x rows x columns)
        array of pixel values.
    signal, noise :
        The signal and background regions.
    frame :
        The frame of a multi-frame image or series.
    noise_estimate :
        "sd" or "mean".
    min_pixels :
        Regions with fewer pixels get a warning.
    pixel_spacing_m :
        (row, column) spacing in metres, for an array `image` with regions in mm.

    Returns
    -------
    SNRResult

    Raises
    ------
    InputError
        If a region lies outside the image or covers no pixel, the method is
        unknown, or the background has zero SD (or a non-positive mean).
    """
    if noise_estimate not in ("sd", "mean"):
        raise FieldError("noise_estimate", noise_estimate, "sd, mean")
    arr, spacing, acq, source = _frame(image, frame, pixel_spacing_m, "IMAGE")
    s, s_mask = _values(arr, signal, spacing)
    b, b_mask = _values(arr, noise, spacing)
    sig_mean = float(s.mean())
    sig_sd = float(s.std(ddof=1)) if s.size > 1 else 0.0
    bg_mean = float(b.mean())
    bg_sd = float(b.std(ddof=1)) if b.size > 1 else 0.0

    if noise_estimate == "sd":
        if not bg_sd > 0:
            raise InputError(
                f"{noise.source}: the background region {noise.describe()} has zero standard "
                f"deviation (a zero-filled or masked background); choose another region or use "
                f"the difference method (two repeated images)"
            )
        method, stat, stat_name, factor = "single-sd", bg_sd, "background SD", RAYLEIGH_SD_FACTOR
        rv_noise = _rel_var_sd(b)
    else:
        if not bg_mean > 0:
            raise InputError(
                f"{noise.source}: the background region {noise.describe()} has mean {bg_mean:g} "
                f"(allowed: > 0 for the background-mean estimate); choose another region or use "
                f"the background-SD estimate (noise estimate sd)"
            )
        method, stat, stat_name, factor = "single-mean", bg_mean, "background mean", RAYLEIGH_MEAN_FACTOR
        rv_noise = _rel_var_mean(b)
    sigma = stat / factor
    snr = sig_mean / sigma
    # Sampling error of the signal mean from the noise (sigma^2 per pixel); the
    # phantom's own non-uniformity is the same on every repeat, so not counted.
    rv_sig = sigma * sigma / (s.size * sig_mean * sig_mean) if sig_mean else 0.0
    se = abs(snr) * math.sqrt(rv_sig + rv_noise)

    warns: list[str | None] = [
        _few_pixels(s.size, "signal region", min_pixels, 1.0 / abs(snr) if snr else 1.0),
        _few_pixels(b.size, "background region", min_pixels, 0.74 if noise_estimate == "sd" else 0.52),
        _clipped_low(b, "background region"),
        _clipped_high(s, "signal region"),
    ]
    n_touch = touching(s_mask, b_mask)
    if n_touch:
        overlap = int(np.count_nonzero(s_mask & b_mask))
        what = f"overlaps the signal region ({overlap} pixels in common)" if overlap else \
            "touches the signal region"
        warns.append(f"regions-touch: the background region {what}; keep air between them")
    ratio = bg_mean / bg_sd if bg_sd > 0 else None
    tol = max(0.10, 5 * 0.70 / math.sqrt(max(b.size, 1)))
    if ratio is not None and b.size >= 30 and abs(ratio / RAYLEIGH_MEAN_OVER_SD - 1) > tol:
        warns.append(
            f"not-rayleigh: the background mean/SD is {ratio:.2f}, expected "
            f"{RAYLEIGH_MEAN_OVER_SD:.2f} for a single-channel magnitude image in air: the "
            f"region may hold signal, ghosts or an offset, or the image is multi-channel, "
            f"parallel-imaging, filtered or not a magnitude image; the Rayleigh factor is then "
            f"wrong (use the difference method)"
        )
    # Air pixels brighter than half the signal are improbable (< 0.03 %) when the
    # SNR exceeds 8; judge that SNR by the better of the two noise estimates
    # (the signal region's own SD is ~sigma at high SNR, and a contaminated
    # background inflates sigma).
    if sig_mean > 0 and sig_mean / 2 > 4 * min(sigma, sig_sd if sig_sd > 0 else sigma):
        bright = float(np.mean(b > sig_mean / 2))
        if bright > 0.01:
            warns.append(
                f"background-signal: {100 * bright:.1f} % of the background region is brighter "
                f"than half the signal mean: it holds signal (phantom edge, ghosting, artefact)"
            )
    if acq.parallel_imaging:
        warns.append(
            f"parallel-imaging: the header reports parallel imaging ({acq.parallel_imaging}): "
            f"the noise varies across the image and the background is not Rayleigh, so the "
            f"single-image SNR is wrong; use the difference method"
        )
    if acq.multichannel:
        warns.append(
            f"multichannel: the header reports multi-channel reception ({acq.multichannel}): a "
            f"combined magnitude background is not Rayleigh (the 0.655 / 1.253 factors are for "
            f"one channel); use the difference method"
        )
    if acq.complex_component and acq.complex_component != "MAGNITUDE":
        warns.append(
            f"not-magnitude: the header says this is a {acq.complex_component} image; the "
            f"Rayleigh correction holds only for magnitude images"
        )
    if acq.intensity_processing:
        warns.append(
            f"intensity-processing: {acq.intensity_processing}: the noise level differs between "
            f"the background and the signal region"
        )
    warns.append(_low_snr(snr))

    return SNRResult(
        snr=snr, method=method, signal_mean=sig_mean, noise_sd=sigma,
        signal_pixels=int(s.size), noise_pixels=int(b.size),
        noise_statistic=stat, noise_statistic_name=stat_name, noise_factor=factor,
        signal_sd=sig_sd, snr_se=se, warnings=tuple(w for w in warns if w),
        source=source, signal_region=signal.describe(), noise_region=noise.describe(),
        details={"background_mean": bg_mean, "background_sd": bg_sd,
                 "background_mean_over_sd": ratio},
    )


def snr_difference(
    image1: ImageLike,
    image2: ImageLike,
    signal: Region,
    *,
    frame1: int = 0,
    frame2: int = 0,
    min_pixels: int = DEFAULT_MIN_PIXELS,
    pixel_spacing_m: tuple[float, float] | None = None,
) -> SNRResult:
    """SNR from two identical acquisitions (NEMA difference method).

    ``snr = mean((M1 + M2) / 2) / (SD(M1 - M2) / sqrt(2))`` over the signal region.

    Parameters
    ----------
    image1, image2 :
        The two images (:class:`~pneumri.mri.io.MRImage` or arrays), same size.
    signal :
        The signal region; the noise is measured in it too.
    frame1, frame2 :
        The frame of each image.
    min_pixels :
        A region with fewer pixels gets a warning.
    pixel_spacing_m :
        (row, column) spacing in metres, for array images with regions in mm.

    Returns
    -------
    SNRResult

    Raises
    ------
    InputError
        If the images differ in size, the region lies outside them, or the two
        images are identical in the region.
    """
    a, sp1, _, src1 = _frame(image1, frame1, pixel_spacing_m, "IMAGE")
    b, sp2, _, src2 = _frame(image2, frame2, pixel_spacing_m, "IMAGE2")
    if a.shape != b.shape:
        raise InputError(
            f"IMAGE2: {src2} is {b.shape[1]}x{b.shape[0]} but IMAGE {src1} is "
            f"{a.shape[1]}x{a.shape[0]} (columns x rows); the difference method needs two "
            f"images of the same size"
        )
    warns: list[str | None] = []
    spacing = sp1 if sp1 is not None else sp2
    if sp1 is not None and sp2 is not None and not all(
        math.isclose(x, y, rel_tol=1e-6) for x, y in zip(sp1, sp2)
    ):
        warns.append(
            f"spacing-differs: the pixel spacings differ ({sp1[0] * 1e3:g}x{sp1[1] * 1e3:g} mm vs "
            f"{sp2[0] * 1e3:g}x{sp2[1] * 1e3:g} mm): the images are not repeats of one acquisition"
        )
    mask = signal.mask(a.shape, spacing)
    s1, s2 = a[mask], b[mask]
    diff = s1 - s2
    d_sd = float(diff.std(ddof=1)) if diff.size > 1 else 0.0
    if not d_sd > 0:
        raise InputError(
            f"IMAGE2: {src2} is identical to IMAGE {src1} in the signal region; the difference "
            f"method needs two separate acquisitions"
        )
    m1, m2 = float(s1.mean()), float(s2.mean())
    avg = 0.5 * (s1 + s2)
    sig_mean = float(avg.mean())
    sig_sd = float(avg.std(ddof=1)) if avg.size > 1 else 0.0
    sigma = d_sd / math.sqrt(2.0)
    snr = sig_mean / sigma
    # Signal-mean variance from the noise only (the average image's spatial
    # non-uniformity is not a sampling error): sigma^2/2 per pixel.
    rv_sig = (sigma * sigma / 2.0) / (avg.size * sig_mean * sig_mean) if sig_mean else 0.0
    se = abs(snr) * math.sqrt(rv_sig + _rel_var_sd(diff))

    warns += [
        _few_pixels(int(mask.sum()), "signal region", min_pixels, 0.71),
        _clipped_high(s1, "signal region of IMAGE"),
        _clipped_high(s2, "signal region of IMAGE2"),
    ]
    drift = (m1 - m2) / sig_mean if sig_mean else 0.0
    drift_se = d_sd / math.sqrt(diff.size) / abs(sig_mean) if sig_mean else 0.0
    if abs(drift) > max(0.02, 5 * drift_se):
        warns.append(
            f"signal-drift: the signal means differ by {100 * drift:+.1f} % between the two "
            f"images ({m1:g} vs {m2:g}): drift, motion or a changed setting between the "
            f"acquisitions adds to the difference SD and lowers the SNR"
        )
    warns.append(_low_snr(snr))
    return SNRResult(
        snr=snr, method="difference", signal_mean=sig_mean, noise_sd=sigma,
        signal_pixels=int(mask.sum()), noise_pixels=int(mask.sum()),
        noise_statistic=d_sd, noise_statistic_name="SD of the difference image",
        noise_factor=math.sqrt(2.0), signal_sd=sig_sd, snr_se=se,
        warnings=tuple(w for w in warns if w), source=f"{src1} - {src2}",
        signal_region=signal.describe(), noise_region=f"{signal.describe()} (difference image)",
        details={"signal_mean_1": m1, "signal_mean_2": m2,
                 "difference_mean": float(diff.mean())},
    )


# --------------------------------------------------------------------------- loss


@dataclass(frozen=True)
class SNRLoss:
    """SNR loss of a condition against a baseline.

    Attributes
    ----------
    baseline_snr, snr :
        The two SNRs.
    loss_pct :
        ``(baseline_snr - snr) / baseline_snr * 100`` (negative: the SNR rose).
    threshold_pct :
        The largest loss that passes.
    passed :
        ``loss_pct <= threshold_pct``.
    loss_se_pct :
        Approximate SE of `loss_pct` when both SNRs carry one, else NaN.
    """

    baseline_snr: float
    snr: float
    loss_pct: float
    threshold_pct: float
    passed: bool
    loss_se_pct: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {
            "baseline_snr": self.baseline_snr,
            "snr": self.snr,
            "loss_pct": self.loss_pct,
            "threshold_pct": self.threshold_pct,
            "passed": self.passed,
            "loss_se_pct": None if math.isnan(self.loss_se_pct) else self.loss_se_pct,
        }


def snr_loss(
    baseline: float | SNRResult,
    condition: float | SNRResult,
    *,
    threshold_pct: float = 10.0,
) -> SNRLoss:
    """SNR loss of `condition` relative to `baseline`, with a pass/fail.

    ``loss = (SNR_baseline - SNR) / SNR_baseline * 100``; the condition passes
    when ``loss <= threshold_pct``.

    Parameters
    ----------
    baseline, condition :
        SNR values or :class:`SNRResult` objects.
    threshold_pct :
        The largest acceptable loss in percent, in [0, 100].

    Returns
    -------
    SNRLoss

    Raises
    ------
    InputError
        If the baseline SNR is not positive or the threshold is out of range.
    """
    b = baseline.snr if isinstance(baseline, SNRResult) else float(baseline)
    c = condition.snr if isinstance(condition, SNRResult) else float(condition)
    thr = float(threshold_pct)
    if not (math.isfinite(thr) and 0.0 <= thr <= 100.0):
        raise FieldError("threshold_pct", threshold_pct, "0 to 100 [%]")
    if not (math.isfinite(b) and b > 0):
        raise FieldError("baseline", b, "a positive SNR", "the baseline SNR")
    if not math.isfinite(c):
        raise InputError(f"CONDITION: SNR {c!r} is not a finite number")
    loss = (b - c) / b * 100.0
    se = float("nan")
    if isinstance(baseline, SNRResult) and isinstance(condition, SNRResult):
        se = 100.0 * abs(c / b) * math.hypot(baseline.snr_se / b, condition.snr_se / c if c else 0.0)
    return SNRLoss(baseline_snr=b, snr=c, loss_pct=loss, threshold_pct=thr,
                   passed=bool(loss <= thr), loss_se_pct=se)
