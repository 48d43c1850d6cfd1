"""Packaging beside ``pyproject.toml`` (which holds the metadata): the packages, and the
repository's top-level ``conf/`` shipped inside the wheel as ``cascade_rl/conf`` (a mapped
package, its config groups namespace subpackages), where
:data:`cascade_rl.config.settings.CONF_DIR` finds it in an installed copy."""

from setuptools import find_namespace_packages, find_packages, setup

CONF = ["cascade_rl.conf", *(f"cascade_rl.conf.{p}" for p in find_namespace_packages("conf"))]

setup(
    packages=[*find_packages(include=["cascade_rl", "cascade_rl.*"]), *CONF],
    package_dir={"cascade_rl.conf": "conf"},
    package_data={p: ["*.yaml"] for p in CONF},
)
