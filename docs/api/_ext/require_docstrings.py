"""A Sphinx extension of the API reference:

- every public name a page documents (a class, function, exception, method or property whose
  name does not start with ``_``) has a docstring, its own or the one it overrides (autodoc's
  ``autodoc_inherit_docstrings``); else a warning, which ``sphinx -W`` turns into a build error;
- a cross-reference to a package name by its defining module (``torchrl_dadp.modules.planner.
  spec.PlannerSpec``) or unqualified (``Normalization``) resolves to the one public name the
  reference documents with that last component (``torchrl_dadp.modules.PlannerSpec``): the
  pages document each name where users import it. Ambiguous or absent names stay unresolved,
  and ``nitpicky`` reports them;
- napoleon's field of several names (``dim, dim_mults: as TemporalUnet``) stays one field
  (Sphinx would read its first names as a type)."""

from __future__ import annotations

import re

from sphinx.util import logging

LOGGER = logging.getLogger(__name__)
CHECKED = ("class", "function", "exception", "method", "property")


def check_docstring(app, what, name, obj, options, lines) -> None:
    """``autodoc-process-docstring``: warn on a public name without a docstring."""
    if what not in CHECKED or name.rpartition(".")[2].startswith("_"):
        return
    if not any(line.strip() for line in lines):
        LOGGER.warning(
            "%s %s has no docstring (a public name of the API reference)",
            what,
            name,
            type="torchrl_dadp",
            subtype="docstring",
        )


_FIELD = re.compile(r"^(\s*:(?:param|type|keyword|kwtype) )([^:]*, [^:]*)(:.*)$")


def join_field_names(app, what, name, obj, options, lines) -> None:
    """``autodoc-process-docstring`` after napoleon: ``:param a, b:`` as ``:param a,b:``."""
    for i, line in enumerate(lines):
        match = _FIELD.match(line)
        if match:
            lines[i] = match[1] + match[2].replace(", ", ",") + match[3]


def resolve_public_name(app, env, node, contnode):
    """``missing-reference``: a package name resolved to its one documented public path."""
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    last = target.rpartition(".")[2]
    if not last or (target != last and not target.startswith("torchrl_dadp.")):
        return None
    domain = env.get_domain("py")
    found = {
        name
        for name, entry in domain.objects.items()
        if name.startswith("torchrl_dadp.")
        and name.rpartition(".")[2] == last
        and not entry.aliased
    }
    if len(found) != 1:
        return None
    (name,) = found
    return domain.resolve_xref(
        env, node["refdoc"], app.builder, node["reftype"], name, node, contnode
    )


def setup(app):
    """Register the checks (autodoc must be loaded first)."""
    app.setup_extension("sphinx.ext.autodoc")
    app.connect("autodoc-process-docstring", check_docstring)
    app.connect("autodoc-process-docstring", join_field_names, priority=600)  # after napoleon
    app.connect("missing-reference", resolve_public_name)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
