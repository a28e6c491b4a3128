"""constraints.txt pins what setup.sh installs: every dependency of pyproject.toml (core and every
extra) has a pin there that its requirement admits, and the suite runs on exactly those pins."""

import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def pins() -> dict[str, str]:
    out = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not an exact pin"
            out[canonicalize_name(name)] = version
    return out


def test_every_dependency_of_pyproject_is_pinned_within_its_requirement():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = [*project["dependencies"], *(r for extra in project["optional-dependencies"].values() for r in extra)]
    pinned = pins()
    for text in requirements:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        if name == "setuptools":  # pip leaves it out of a freeze (the build backend's own)
            continue
        assert name in pinned, f"{req.name} is not pinned in constraints.txt (regenerate it, see its header)"
        assert req.specifier.contains(pinned[name], prereleases=True), f"{req.name}=={pinned[name]} does not meet {text!r}"


def test_the_suite_runs_on_the_pinned_versions():
    mismatched = {name: (version, metadata.version(name)) for name, version in pins().items()
                  if metadata.version(name) != version}
    assert not mismatched, f"installed versions differ from constraints.txt (pinned, installed): {mismatched}"
