"""Maps the design's top-level folders onto sub-packages of the one import name `hapticalign`.

`daemon/` installs as `hapticalign.daemon`, never as a bare `daemon` (python-daemon owns that
name), and likewise for the other parts. Sub-packages are found, so adding a folder with an
`__init__.py` under a part needs no edit here.
"""
from setuptools import find_packages, setup

PARTS = ("daemon", "drivers", "models", "sim_devices", "bench", "gateway")

package_dir = {"hapticalign": "hapticalign"}
packages = ["hapticalign"] + [f"hapticalign.{sub}" for sub in find_packages("hapticalign")]
for part in PARTS:
    package_dir[f"hapticalign.{part}"] = part
    packages.append(f"hapticalign.{part}")
    packages += [f"hapticalign.{part}.{sub}" for sub in find_packages(part)]

setup(packages=packages, package_dir=package_dir)
