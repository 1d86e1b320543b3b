"""Print the project's runtime and test requirements from pyproject.toml, one per line.

The Makefile installs these into .venv before building the package without build
isolation, so a rebuild after a C++ change needs no network and no dependency resolution.
"""

import sys
import tomllib
from pathlib import Path

pyproject = tomllib.loads(Path(sys.argv[1]).read_text())
requirements = list(pyproject["build-system"]["requires"])
requirements += pyproject["project"]["dependencies"]
for extra in sys.argv[2:]:
    requirements += pyproject["project"]["optional-dependencies"][extra]
print("\n".join(requirements))
