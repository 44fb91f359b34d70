"""swatchlab: photo calibration and measurement for fabric appearance capture."""

__version__ = "0.1.0"
