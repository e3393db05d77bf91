"""Every place the repository's code could run code that a file names: an audit of the syntax tree,
not of strings (the security tests' helper, not a test module).

    python test/loader_audit.py          # the findings over the repository, and the allowed sites

It reads every Python file of the repository (library, examples, benchmarks, sota-check, docs,
tests and their helpers, setup.py) and the Python of its shell scripts (``python -c "..."`` and
``python - <<'EOF'`` blocks of every ``*.sh`` and of ``.ci/``), resolves each call's name through
the file's imports (``import torch as T``, ``from torch import load as L``, ``from yaml import
Loader``) and reports each call that can run code from what it reads:

- unpicklers: ``pickle`` / ``cPickle`` / ``dill`` / ``cloudpickle`` / ``joblib`` / ``shelve`` /
  ``marshal`` / ``jsonpickle`` loads, ``pandas.read_pickle``; importing those modules at all;
- ``torch.load`` (``torch.serialization.load``, ``torch.hub.load_state_dict_from_url``) without
  ``weights_only=True``; ``torch.hub.load`` (it imports a repository's ``hubconf.py``);
- ``numpy.load`` with ``allow_pickle`` other than ``False`` (its default is ``False``);
- YAML: ``yaml.load`` / ``load_all`` without a safe loader, ``unsafe_load``, ``full_load``, and
  any use of ``yaml.Loader`` / ``UnsafeLoader`` / ``FullLoader``;
- tensordict's and TorchRL's loaders that read ``other.pickle`` (``tensordict.load``,
  ``load_memmap``, ``TensorDict.load``, ``Trainer.load_from_file``), whatever object they are
  called on;
- ``load`` / ``loads`` called on an object whose type the audit cannot tell;
- imports of a name that is not a literal (``importlib.import_module(x)``, ``__import__(x)``),
  ``exec`` / ``eval`` / ``compile`` of a non-literal, Hydra's ``instantiate`` / ``call`` /
  ``get_class`` / ``get_method`` / ``get_object`` and ``pydoc.locate``.

A finding is allowed only at a site of :data:`ALLOWED` (file and call), each with its reason.
"""

from __future__ import annotations

import ast
import re
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIPPED = {".git", "build", "dist", "outputs", "multirun", "datasets", "__pycache__", ".gl", ".whl"}

UNPICKLING_MODULES = {
    "pickle",
    "cPickle",
    "_pickle",
    "dill",
    "cloudpickle",
    "joblib",
    "shelve",
    "marshal",
    "jsonpickle",
}
ALWAYS = {
    "pandas.read_pickle",
    "torch.hub.load",
    "pydoc.locate",
    "hydra.utils.instantiate",
    "hydra.utils.call",
    "hydra.utils.get_class",
    "hydra.utils.get_method",
    "hydra.utils.get_object",
    "yaml.unsafe_load",
    "yaml.unsafe_load_all",
    "yaml.full_load",
    "yaml.full_load_all",
    "tensordict.load",
    "tensordict.load_memmap",
    "tensordict.TensorDict.load",
    "tensordict.TensorDict.load_memmap",
    "tensordict.TensorDictBase.load_memmap",
    "tensordict.TensorDict.from_memmap",
}
# attribute names that read pickles whatever they are called on (an object of unknown type)
PICKLING_METHODS = {"load_memmap", "load_from_file", "read_pickle", "from_memmap"}
TORCH_LOADS = {"torch.load", "torch.serialization.load", "torch.hub.load_state_dict_from_url"}
UNSAFE_YAML_LOADERS = {
    "yaml.Loader",
    "yaml.UnsafeLoader",
    "yaml.FullLoader",
    "yaml.CLoader",
    "yaml.CUnsafeLoader",
    "yaml.CFullLoader",
}
SAFE_YAML_LOADERS = {"yaml.SafeLoader", "yaml.CSafeLoader", "yaml.BaseLoader", "yaml.CBaseLoader"}
DYNAMIC_IMPORTS = {"importlib.import_module", "__import__", "importlib.__import__"}
EVALUATORS = {"exec", "eval", "compile"}

# (file, call) -> why that site may do it
ALLOWED = {
    ("torchrl_dadp/trainers/trainer.py", "?.load_from_file"): (
        "TorchRL's Trainer state, read right after refuse_code_in_state refused any file that is "
        "not JSON or a raw tensor (no other.pickle can reach tensordict's loader)"
    ),
    ("torchrl_dadp/envs/custom.py", "importlib.import_module"): (
        "the user's own env factory or 'module:Id' prefix; a task read from a file reaches it "
        "only through EvalTask.from_record / from_config(source=...), which refuse it without "
        "trust_code=True"
    ),
    ("test/conftest.py", "importlib.import_module"): (
        "the literal package names of a tuple in the file (gymnasium_robotics, pettingzoo)"
    ),
    ("setup.py", "exec"): "the package's own torchrl_dadp/_version.py, for its version string",
    (
        "test/test_readme.py",
        "exec",
    ): "the README's own code blocks: the test runs them as a user would",
    ("test/test_readme.py", "compile"): "the README's own code blocks, compiled to run them",
    ("test/test_security.py", "tensordict.load"): (
        "the planted pickle: the test shows tensordict's loader runs it, then that the trainer "
        "refuses the state before any load"
    ),
}


@dataclass(frozen=True)
class Finding:
    path: str
    line: int
    call: str
    why: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.call}: {self.why}"


def _aliases(tree: ast.AST) -> dict[str, str]:
    """Each local name bound by an import, anywhere in the file, to its dotted origin."""
    names: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname:
                    names[alias.asname] = alias.name
                else:
                    head = alias.name.split(".")[0]
                    names[head] = head
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            for alias in node.names:
                names[alias.asname or alias.name] = f"{node.module}.{alias.name}"
    return names


def _dotted(node: ast.AST, aliases: dict[str, str]) -> str | None:
    """``a.b.c`` of a name or attribute chain, its head resolved through ``aliases`` (an
    unknown head, a local object, is ``?``)."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(aliases.get(node.id, node.id if not parts else "?"))
    elif parts:
        parts.append("?")  # a call's result, a subscript, ...
    else:
        return None
    return ".".join(reversed(parts))


def _keyword(call: ast.Call, name: str, position: int | None = None):
    for keyword in call.keywords:
        if keyword.arg == name:
            return keyword.value
    if position is not None and len(call.args) > position:
        return call.args[position]
    return None


def _is_constant(node, value) -> bool:
    return isinstance(node, ast.Constant) and node.value is value


def _literal(node) -> bool:
    return isinstance(node, ast.Constant) and isinstance(node.value, str)


def _why(name: str, call: ast.Call | None, aliases: dict[str, str]) -> str | None:
    """Why the call (or, with ``call=None``, the bare use) of ``name`` can run code from a file."""
    head = name.split(".")[0]
    if call is None:
        return "an unsafe YAML loader" if name in UNSAFE_YAML_LOADERS else None
    if head in UNPICKLING_MODULES:
        return "an unpickler"
    if name in ALWAYS:
        return "reads pickles or imports what it is given"
    if name.rpartition(".")[2] in PICKLING_METHODS:
        return "reads a pickled entry when the folder has one"
    if name in ("?.load", "?.loads"):
        return "a load of an object of unknown type (name its module: import it)"
    if name in TORCH_LOADS:
        flag = _keyword(call, "weights_only")
        return None if _is_constant(flag, True) else "torch.load without weights_only=True"
    if name in ("numpy.load",):
        flag = _keyword(call, "allow_pickle")
        return None if flag is None or _is_constant(flag, False) else "numpy.load with pickles"
    if name in ("yaml.load", "yaml.load_all"):
        loader = _keyword(call, "Loader", 1)
        safe = loader is not None and _dotted(loader, aliases) in SAFE_YAML_LOADERS
        return None if safe else "yaml.load without a safe loader"
    if name in DYNAMIC_IMPORTS or name in EVALUATORS:
        return (
            None if call.args and _literal(call.args[0]) else "imports or runs a name it is given"
        )
    return None


def audit_source(source: str, path: str) -> list[Finding]:
    """The findings of one file's Python ``source`` (``path`` names it)."""
    tree = ast.parse(source, filename=path)
    aliases = _aliases(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            modules = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
            )
            for module in modules:
                if module.split(".")[0] in UNPICKLING_MODULES:
                    found.append(Finding(path, node.lineno, module, "imports an unpickler"))
        elif isinstance(node, ast.Call):
            name = _dotted(node.func, aliases)
            why = name and _why(name, node, aliases)
            if why:
                found.append(Finding(path, node.lineno, name, why))
        elif isinstance(node, (ast.Name, ast.Attribute)) and isinstance(node.ctx, ast.Load):
            name = _dotted(node, aliases)
            why = name and _why(name, None, aliases)
            if why:
                found.append(Finding(path, node.lineno, name, why))
    return found


_INLINE = re.compile(r"\bpython3?(?:\s+-[A-Za-z]+)*\s+-c\s+")
_HEREDOC = re.compile(
    r"\bpython3?\s+-(?:\s[^\n]*)?<<-?\s*(['\"]?)(\w+)\1[^\n]*\n(.*?)\n\s*\2\n", re.S
)


def shell_python(text: str) -> list[tuple[int, str]]:
    """The Python of a shell script: ``(line, code)`` of each ``python -c CODE`` and each
    ``python - <<'EOF'`` block."""
    out = []
    for match in _INLINE.finditer(text):
        lexer = shlex.shlex(text[match.end() :], posix=True, punctuation_chars=True)
        lexer.commenters = ""
        out.append((text.count("\n", 0, match.start()) + 1, next(iter(lexer), "")))
    for match in _HEREDOC.finditer(text):
        out.append((text.count("\n", 0, match.start(3)) + 1, match.group(3)))
    return out


def repository_sources(root: Path = ROOT) -> list[tuple[str, int, str]]:
    """``(path, first line, Python source)`` of every Python file and every shell script's Python."""
    out = []
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if (
            any(part in SKIPPED or part.endswith(".egg-info") for part in rel.parts)
            or not path.is_file()
        ):
            continue
        if path.suffix == ".py":
            out.append((str(rel), 1, path.read_text()))
        elif path.suffix == ".sh" or rel.parts[0] == ".ci":
            out += [(str(rel), line, code) for line, code in shell_python(path.read_text())]
    return out


def audit(root: Path = ROOT) -> tuple[list[Finding], list[Finding]]:
    """``(unallowed, allowed)`` findings over the repository."""
    unallowed, allowed = [], []
    for path, first, source in repository_sources(root):
        for finding in audit_source(source, path):
            finding = Finding(path, finding.line + first - 1, finding.call, finding.why)
            (allowed if (path, finding.call) in ALLOWED else unallowed).append(finding)
    return unallowed, allowed


if __name__ == "__main__":
    bad, ok = audit()
    for finding in ok:
        print(f"allowed  {finding}  ({ALLOWED[(finding.path, finding.call)]})")
    for finding in bad:
        print(f"REFUSED  {finding}")
    sys.exit(1 if bad else 0)
