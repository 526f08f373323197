"""Pictures of results (matplotlib / pyvista off-screen), always written as PNG files."""
