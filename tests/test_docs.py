"""The documentation: self-contained (no reference outside the repository), and the mkdocs site builds.

- No tracked file points at the team's private notes or the papers' texts outside the repository: what
  the code needs from them is in `docs/` (`docs/model-readings.md`, `docs/statics-model.md`, ...).
- Every public module of `cdpr_jax` has a `::: module` block in `docs/api/*.md`, and every TOML example in
  `docs/*.md` is valid TOML.
- `mkdocs build --strict` (warnings are errors: broken links, unresolved cross-references, docstring
  problems) succeeds into a temporary directory. mkdocs and mkdocstrings-python are in the `test` extra;
  the test is skipped only where they are not installed.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# spelled in pieces, so that this file does not match itself
FORBIDDEN = ("../" + "shared", "shared" + "/seeds", "MODEL" + "_NOTES")
BUILD_LIMIT_S = 30.0


def _tracked_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True
    ).stdout.decode()
    return [ROOT / p for p in out.split("\0") if p]


def test_no_reference_outside_the_repository():
    hits = []
    for path in _tracked_files():
        if not path.is_file():  # deleted in the work tree, or a submodule
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue  # binary
        for n, line in enumerate(text.splitlines(), 1):
            for word in FORBIDDEN:
                if word in line:
                    hits.append(f"{path.relative_to(ROOT)}:{n}: {word!r}")
    assert not hits, (
        "files point outside the repository (move what they need into docs/ and cite docs/):\n"
        + "\n".join(hits)
    )


def _public_modules() -> set[str]:
    pkg = ROOT / "cdpr_jax"
    mods = set()
    for f in pkg.rglob("*.py"):
        parts = f.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if any(p.startswith("_") for p in parts) or "cli" in parts:
            continue  # private, `python -m cdpr_jax`, and the command line (documented in README.md)
        mods.add(".".join(parts))
    return mods


def test_every_public_module_has_an_api_page():
    documented = set()
    for page in (ROOT / "docs" / "api").glob("*.md"):
        documented |= set(re.findall(r"^::: *([\w.]+)", page.read_text(encoding="utf-8"), re.M))
    missing = sorted(_public_modules() - documented)
    assert not missing, f"modules without a `::: module` block in docs/api/*.md: {missing}"
    unknown = sorted(documented - _public_modules())
    assert not unknown, f"docs/api/*.md documents modules that do not exist: {unknown}"


def test_api_index_lists_every_export():
    """`docs/api/index.md` names every `cdpr_jax.<name>` of `cdpr_jax._EXPORTS` (read without importing)."""
    tree = ast.parse((ROOT / "cdpr_jax" / "__init__.py").read_text(encoding="utf-8"))
    exports = next(
        ast.literal_eval(node.value)
        for node in tree.body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "_EXPORTS"
    )
    page = (ROOT / "docs" / "api" / "index.md").read_text(encoding="utf-8")
    missing = sorted(n for names in exports.values() for n in names if f"`{n}`" not in page)
    assert not missing, f"add to the table of docs/api/index.md: {missing}"


def test_toml_examples_parse():
    blocks = [
        (page.name, block)
        for page in sorted((ROOT / "docs").glob("*.md"))
        for block in re.findall(r"^```toml\n(.*?)^```", page.read_text(encoding="utf-8"), re.M | re.S)
    ]
    assert blocks
    for name, block in blocks:
        try:
            tomllib.loads(block)
        except tomllib.TOMLDecodeError as e:
            pytest.fail(f"{name}: a TOML example does not parse: {e}\n{block}")


def test_mkdocs_builds_strict(tmp_path: Path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings_handlers.python")
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    took = time.perf_counter() - t0
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    print(f"\nmkdocs build --strict: {took:.1f} s")
    assert (tmp_path / "site" / "api" / "statics" / "index.html").is_file()
    assert took < BUILD_LIMIT_S, f"the docs build took {took:.1f} s (limit {BUILD_LIMIT_S} s)"


def test_cli_page_is_the_parsers():
    """`docs/cli.md` is what the parsers print (regenerate with `python -m cdpr_jax.cli.reference >
    docs/cli.md`): every subcommand is documented with its current options."""
    from cdpr_jax.cli import HANDLERS
    from cdpr_jax.cli.reference import markdown

    page = (ROOT / "docs" / "cli.md").read_text()
    for name in HANDLERS:
        assert f"## `cdpr-jax {name}`" in page, name
    assert page == markdown(), "docs/cli.md is stale: python -m cdpr_jax.cli.reference > docs/cli.md"
