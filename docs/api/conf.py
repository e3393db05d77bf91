"""Sphinx configuration of torchrl_dadp's API reference (``docs/api``), built from the docstrings:

    python -m pip install -e ".[docs]"
    python -m sphinx -W -b html docs/api docs/api/_build/html

``-W`` turns every warning into an error: a broken cross-reference to the package's own names
(``nitpicky``) or a public name without a docstring (``_ext/require_docstrings.py``) fails the
build. Names of torch, TorchRL and tensordict link to their references through intersphinx when
their inventories can be fetched; offline they stay plain text (an empty local fallback
inventory, so a machine without internet builds the same pages without a warning).
"""

from __future__ import annotations

import sys
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import torchrl_dadp  # noqa: E402

project = "torchrl_dadp"
author = "torchrl_dadp developers"
release = version = torchrl_dadp.__version__
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.intersphinx",
    "sphinx.ext.viewcode",
    "require_docstrings",
]
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path: list[str] = []

autodoc_member_order = "bysource"
# the types are the docstrings' (napoleon's "x (int, optional)"); the annotations name private
# helper types and TYPE_CHECKING imports that no page documents
autodoc_typehints = "none"
# undocumented members are listed too, so that require_docstrings sees (and refuses) them
# (a LossModule's default_keys is its private _AcceptedKeys class, listed as tensor_keys)
autodoc_default_options = {
    "members": True,
    "undoc-members": True,
    "exclude-members": "default_keys",
}
napoleon_google_docstring = True
napoleon_preprocess_types = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
nitpicky = True
# names outside the package are links when intersphinx resolves them, never build errors
nitpick_ignore_regex = [
    (r"py:.*", r"(torch|torchrl|tensordict|numpy|np|gymnasium|hydra|omegaconf|h5py|minari)(\..*)?"),
    (r"py:.*", r"(collections\.abc|typing|pathlib|os)\..*"),
    (r"py:.*", r"(NestedKey|Tensor|TensorDictBase|TensorDict|PathLike|Path|Callable|Mapping)"),
    # unqualified names in torch's inherited docstrings (nn.Module.forward) and the builtins
    (r"py:.*", r"(Sequence|Any|Module|nn\.Module|Trainer|callable|iterable|logging\.Logger)"),
]


def _fallback_inventory() -> str:
    """An empty inventory (intersphinx's format) beside the build: the fallback of every mapping."""
    path = HERE / "_build" / "empty.inv"
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists():
        header = (
            b"# Sphinx inventory version 2\n# Project: none\n# Version: 0\n"
            b"# The remainder of this file is compressed using zlib.\n"
        )
        path.write_bytes(header + zlib.compress(b""))
    return str(path)


_EMPTY = _fallback_inventory()
intersphinx_mapping = {
    "python": ("https://docs.python.org/3", (None, _EMPTY)),
    "torch": ("https://docs.pytorch.org/docs/stable", (None, _EMPTY)),
    "torchrl": ("https://docs.pytorch.org/rl/stable", (None, _EMPTY)),
    "tensordict": ("https://docs.pytorch.org/tensordict/stable", (None, _EMPTY)),
}
intersphinx_timeout = 5
