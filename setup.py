"""The one thing pyproject.toml cannot say: the sub-packages of the mapped schemas/ and services/ directories."""

from setuptools import find_packages, setup

MAPPED = ("schemas", "services")  # installed as rssiloc.schemas, rssiloc.services (pyproject's package-dir)


def packages() -> list[str]:
    names = ["rssiloc"]
    for top in MAPPED:
        names += [f"rssiloc.{top}"] + [f"rssiloc.{top}.{sub}" for sub in find_packages(top)]
    return names


setup(packages=packages())
