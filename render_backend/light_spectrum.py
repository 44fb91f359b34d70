"""A light's spectral power, sampled: the one place D65, blackbody and tabulated spectra become numbers."""

from __future__ import annotations

import numpy as np

from configuration import Spectrum

VISIBLE_NM = np.arange(360.0, 831.0, 5.0)
_SECOND_RADIATION_CONSTANT = 0.014387769  # h c / k, metre kelvin


def spectral_power(mi, spectrum: Spectrum, wavelengths_nm: np.ndarray) -> np.ndarray:
    """Relative spectral power at `wavelengths_nm`: Mitsuba's CIE D65, Planck's law, or the table
    (linearly interpolated, zero outside it). `mi` is Mitsuba with any variant set."""
    wavelengths_nm = np.asarray(wavelengths_nm, dtype=float)
    if spectrum.kind == "d65":
        return np.array(mi.cie_d65(mi.Float(wavelengths_nm)), dtype=float)
    if spectrum.kind == "blackbody":
        metres = wavelengths_nm * 1e-9
        return 1.0 / (metres**5 * (np.exp(_SECOND_RADIATION_CONSTANT / (metres * spectrum.kelvin)) - 1.0))
    return np.interp(wavelengths_nm, spectrum.wavelengths_nm, spectrum.values, left=0.0, right=0.0)
