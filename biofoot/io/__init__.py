"""File formats and safe writing (atomic files and folders) at one boundary."""

from biofoot.io.atomic import atomic_dir, atomic_path, write_json, write_text

__all__ = ["atomic_dir", "atomic_path", "write_json", "write_text"]
