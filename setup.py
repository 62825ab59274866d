"""One import name, `hapticalign`, over the design's top-level folders.

`daemon/`, `drivers/`, `models/`, `sim_devices/`, `gateway/`, `demo/`, `collect/` and `bench/` stay at the top
of the tree, where a newcomer looks for them, and are reached as `hapticalign.<part>` through committed symlinks
`hapticalign/<part> -> ../<part>` (never as a bare `daemon`: python-daemon owns that name). Plain
package discovery follows the links, so static tools and IDEs resolve every import, an editable
install is a plain path entry, and the wheel holds real files. A new part is a folder plus one link.
"""
from setuptools import find_packages, setup

setup(packages=find_packages(include=["hapticalign", "hapticalign.*"]))
