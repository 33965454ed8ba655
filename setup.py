"""Package discovery (the rest of the metadata is in pyproject.toml).

Every package under ``uam_drake/`` is found, so a new subpackage cannot be
left out of a wheel; the top-level ``models/`` folder and its subfolders
join them as ``uam_drake.models`` (mapped in pyproject.toml's
``package-dir``), holding the model files as package data.
"""

from setuptools import find_namespace_packages, find_packages, setup

setup(packages=find_packages(include=["uam_drake", "uam_drake.*"])
      + ["uam_drake.models"]
      + [f"uam_drake.models.{name}"
         for name in find_namespace_packages(where="models")])
