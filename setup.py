"""The one thing pyproject.toml cannot say: the presets in configs/ ship inside the wheel as
adapt/configs (adapt.config.presets finds them there), from the same files a checkout reads."""

from pathlib import Path

from setuptools import find_packages, setup

PRESETS = ["adapt.configs", *(f"adapt.configs.{d.name}" for d in sorted(Path("configs").iterdir()) if d.is_dir())]

setup(
    packages=[*find_packages(include=["adapt", "adapt.*"]), *PRESETS],
    package_dir={"adapt.configs": "configs"},
    package_data={p: ["*.yaml"] for p in PRESETS},
)
