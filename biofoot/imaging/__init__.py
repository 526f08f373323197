"""Imaging stage: CT volumes, DICOM series reading/writing and the synthetic foot phantom."""

from biofoot.imaging.dicom import SeriesInfo, list_series, read_ct, write_ct
from biofoot.imaging.phantom import Phantom, make_phantom
from biofoot.imaging.volume import Volume

__all__ = ["Phantom", "SeriesInfo", "Volume", "list_series", "make_phantom", "read_ct", "write_ct"]
