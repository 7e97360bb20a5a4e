"""Map the top-level folders onto one import name: core/ -> rodforesight.core, and so on.

pyproject.toml holds the metadata; this file only computes the package list, so that a new
sub-package is installed without editing a hand-kept list.
"""

from setuptools import find_packages, setup

TOP = ["core", "backends", "perception", "policies"]

packages, package_dir = [], {}
for top in TOP:
    for pkg in [top, *(f"{top}.{p}" for p in find_packages(top))]:
        name = f"rodforesight.{pkg}"
        packages.append(name)
        package_dir[name] = pkg.replace(".", "/")

setup(packages=packages, package_dir=package_dir)
