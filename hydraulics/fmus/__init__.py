"""Reference FMUs shipped with the hydraulics library (C sources + build script)."""
