"""Map the top-level folders onto one import name: core/ -> rodforesight.core, and so on.

One exception: core/testing/ is installed as ``rodforesight.testing`` (the public conformance checks).

pyproject.toml holds the metadata; this file only computes the package list, so that a new
sub-package is installed without editing a hand-kept list.
"""

from setuptools import find_packages, setup

TOP = ["core", "backends", "perception", "policies", "sdk", "experiments"]

# core/testing is the public rodforesight.testing (conformance checks for plugin authors), not rodforesight.core.testing
RENAMED = {"core.testing": "testing"}

packages, package_dir = [], {}
for top in TOP:
    for pkg in [top, *(f"{top}.{p}" for p in find_packages(top))]:
        head = next((old for old in RENAMED if pkg == old or pkg.startswith(old + ".")), None)
        name = f"rodforesight.{RENAMED[head] + pkg[len(head):] if head else pkg}"
        packages.append(name)
        package_dir[name] = pkg.replace(".", "/")

setup(packages=packages, package_dir=package_dir)
