"""Issue 11, item 7: io reads pixels, feco traces; no import cycle, no cache of traced stacks."""

from __future__ import annotations

import ast
from pathlib import Path

import ehd_pipeline

PKG = Path(ehd_pipeline.__file__).resolve().parent


def _imports(path: Path) -> set[str]:
    """Every module a source file imports (module-level or inside functions), resolved."""
    tree = ast.parse(path.read_text())
    rel = path.relative_to(PKG.parent).with_suffix("")
    package = ".".join(rel.parts[:-1])
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
    return out


def test_io_imports_nothing_from_feco():
    offenders = {}
    for path in (PKG / "io").glob("*.py"):
        bad = sorted(m for m in _imports(path) if m.startswith("ehd_pipeline.feco"))
        if bad and path.name != "registry.py":
            offenders[path.name] = bad
    assert not offenders, offenders
    # the registry names the FECO format module as a string (a plugin list), it does not
    # import the tracing
    assert not any(m.startswith("ehd_pipeline.feco") for m in _imports(PKG / "io" / "registry.py"))


def test_no_module_level_cache_of_traced_stacks():
    import ehd_pipeline.feco.profiles as prof
    import ehd_pipeline.io.feco_stack as fs

    assert not hasattr(fs, "traced") and not hasattr(fs, "_TRACED")
    for mod in (fs, prof):
        caches = [
            k
            for k, v in vars(mod).items()
            if isinstance(v, dict) and k.isupper() and k not in ("FLAGS",)
        ]
        assert not caches, (mod.__name__, caches)


def test_load_goes_through_the_feco_entry_point():
    from ehd_pipeline.io import formats

    fmt = formats()["feco-stack"]
    assert fmt.loader.__module__ == "ehd_pipeline.feco._format"
    from ehd_pipeline.feco import load_profiles, trace_stack  # the documented entry points

    assert callable(load_profiles) and callable(trace_stack)
