"""The package list for setuptools; everything else is in pyproject.toml.

pyproject.toml cannot combine automatic package discovery with the ``package-dir`` mapping that
installs the top-level ``cli/``, ``schemas/`` and ``sample_logs/`` folders inside the
``workbench`` package, so the list is computed here: every package under ``workbench/`` (a new
subpackage needs no edit), ``workbench.cli``, and the data folders with their subfolders (which
pyproject.toml's package-data patterns select files from).
"""

from setuptools import find_namespace_packages, find_packages, setup

DATA_FOLDERS = {"workbench.schemas": "schemas", "workbench.sample_logs": "sample_logs"}

data_packages = [
    f"{package}.{sub}"
    for package, folder in DATA_FOLDERS.items()
    for sub in find_namespace_packages(folder)
]
setup(
    packages=[
        *find_packages(include=["workbench", "workbench.*"]),
        "workbench.cli",
        *DATA_FOLDERS,
        *data_packages,
    ]
)
