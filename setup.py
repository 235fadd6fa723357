"""Maps the top-level folders (which show the architecture) under the rowpilot package.

nodes/, drivers/, recorder/, sim/ and evals/ install as rowpilot.nodes, rowpilot.drivers, ...; nothing
named nodes, drivers, recorder, sim or evals lands at the top of site-packages (tests/test_packaging.py
builds the wheel and checks). Subpackages are found automatically, so a new node needs no edit here.
"""
from setuptools import find_packages, setup

PACKAGE_DIRS = {
    "rowpilot": "rowpilot",
    "rowpilot.nodes": "nodes",
    "rowpilot.drivers": "drivers",
    "rowpilot.recorder": "recorder",
    "rowpilot.sim": "sim",
    "rowpilot.evals": "evals",
}

packages = []
for package, folder in PACKAGE_DIRS.items():
    packages.append(package)
    packages += [f"{package}.{sub}" for sub in find_packages(folder)]

setup(packages=packages, package_dir=PACKAGE_DIRS)
