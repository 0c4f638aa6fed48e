"""From scene radiance to a stored image: exposure, blur, photon and read noise, quantisation.

The sensor is modelled as MER's hazcam CCD read by a 12-bit converter (MER_FACTS §2): a
radiance image ``L`` (scene units, 1 = a white Lambertian surface in full sun) becomes

    DN = bias + gain · exposure · full_scale · L  +  noise           (photon + read noise)

with photon noise of variance ``signal / electrons_per_dn`` (DN²) and Gaussian read noise, then
rounded and clipped to 12 bits. 16-bit PNGs keep those 12 significant bits (as the PDS products
do, ``SAMPLE_BIT_MASK = 2#0000111111111111#``); 8-bit images keep the top 8.

Half-resolution images are 2x2 averages of the full-resolution ones (``spec/dataset-v1.md``),
taken before quantisation as the flight software's downsampling did.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

__all__ = [
    "Exposure",
    "Sensor",
    "blur",
    "downsample_2x2",
    "expose",
    "quantise",
]

Float32Array = npt.NDArray[np.float32]


@dataclass(frozen=True)
class Sensor:
    """Constant properties of the camera's detector and converter.

    Parameters
    ----------
    full_scale_dn : float
        Mean DN of a radiance of 1 at exposure and gain 1.
    bias_dn : float
        Offset (dark level) in DN.
    electrons_per_dn : float
        Conversion factor; photon-noise variance in DN² is signal_dn / electrons_per_dn.
    read_noise_dn : float
        Standard deviation of the read noise in DN.
    bits : int
        Converter resolution; values are clipped to ``2**bits - 1``.
    blur_sigma_px : float
        Optical blur (Gaussian point-spread function) at full resolution, pixels.
    """

    full_scale_dn: float = 3800.0
    bias_dn: float = 40.0
    electrons_per_dn: float = 28.0
    read_noise_dn: float = 1.6
    bits: int = 12
    blur_sigma_px: float = 0.6

    @property
    def max_dn(self) -> int:
        return int(2**self.bits - 1)


@dataclass(frozen=True)
class Exposure:
    """Per-image exposure: a scale on the signal (exposure time times gain) and a haze level.

    ``haze`` adds a uniform veil (dust on the window, scattered light) of that radiance and
    ``noise`` turns photon and read noise off for noise-free renders in tests.
    """

    scale: float = 1.0
    haze: float = 0.0
    noise: bool = True


def blur(image: npt.NDArray[np.floating], sigma_px: float) -> Float32Array:
    """Gaussian blur with standard deviation ``sigma_px`` (no-op when 0), float32 out."""
    out = np.asarray(image, dtype=np.float32)
    if sigma_px <= 0.0:
        return out
    return np.asarray(
        cv2.GaussianBlur(
            out, (0, 0), sigmaX=sigma_px, sigmaY=sigma_px, borderType=cv2.BORDER_REFLECT
        ),
        dtype=np.float32,
    )


def downsample_2x2(image: npt.NDArray[np.floating]) -> Float32Array:
    """Exact 2x2 block average: (2H, 2W) -> (H, W).

    Pixel (i, j) of the result is the mean of full-resolution pixels 2i..2i+1, 2j..2j+1, so a
    full-resolution coordinate x lands at (x - 0.5) / 2 (``spec/dataset-v1.md``).
    """
    img = np.asarray(image, dtype=np.float32)
    h, w = img.shape
    if h % 2 or w % 2:
        raise ValueError(f"image must have even height and width, got {img.shape}")
    blocks = img.reshape(h // 2, 2, w // 2, 2)
    return np.asarray(blocks.mean(axis=(1, 3), dtype=np.float32), dtype=np.float32)


def expose(
    radiance: npt.NDArray[np.floating],
    exposure: Exposure,
    sensor: Sensor,
    rng: np.random.Generator,
) -> Float32Array:
    """Radiance to DN (float32, not yet rounded): signal, haze, photon and read noise.

    Parameters
    ----------
    radiance : (H, W) ndarray
        Scene radiance (after blur), 1 = white surface in full sun.
    exposure : Exposure
    sensor : Sensor
    rng : numpy.random.Generator
        Source of the noise; not used when ``exposure.noise`` is False.

    Returns
    -------
    (H, W) float32 ndarray
        DN before rounding and clipping.
    """
    gain = np.float32(exposure.scale * sensor.full_scale_dn)
    signal = np.add(radiance, np.float32(exposure.haze), dtype=np.float32)
    signal *= gain
    np.maximum(signal, 0.0, out=signal)
    if exposure.noise:
        # Poisson photon noise in its Gaussian limit (signals are hundreds of electrons or more)
        # plus read noise, summed in variance.
        sigma = signal * np.float32(1.0 / sensor.electrons_per_dn)
        sigma += np.float32(sensor.read_noise_dn**2)
        np.sqrt(sigma, out=sigma)
        sigma *= rng.standard_normal(signal.shape, dtype=np.float32)
        signal += sigma
    signal += np.float32(sensor.bias_dn)
    return np.asarray(signal, dtype=np.float32)


def quantise(
    dn: npt.NDArray[np.floating], sensor: Sensor, *, bit_depth: int = 16
) -> npt.NDArray[np.uint16] | npt.NDArray[np.uint8]:
    """Round and clip DN to the converter's range, then store as 16-bit or 8-bit.

    ``bit_depth=16`` keeps the ``sensor.bits`` significant bits in a uint16; ``bit_depth=8``
    keeps the top 8 of them (DN >> (bits - 8)) in a uint8.
    """
    if bit_depth not in (8, 16):
        raise ValueError(f"bit_depth must be 8 or 16, got {bit_depth!r}")
    rounded = np.rint(dn)
    np.clip(rounded, 0, sensor.max_dn, out=rounded)
    values = rounded.astype(np.uint16)
    if bit_depth == 16:
        return np.asarray(values, dtype=np.uint16)
    return np.asarray(values >> (sensor.bits - 8), dtype=np.uint8)
