"""The package's imports point one way, as docs/architecture.md draws them (at run time and under TYPE_CHECKING)."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "torchrl_mural"


def drawn_layers() -> dict[str, int]:
    """The layers of docs/architecture.md's line ``Layers, bottom to top: `a` < `b`, `c` < ...``: a rank each."""
    text = (REPO / "docs" / "architecture.md").read_text()
    line = re.search(r"^Layers, bottom to top: (.+)$", text, flags=re.M)
    assert line, "docs/architecture.md must draw the layers on one line 'Layers, bottom to top: ...'"
    ranks = {}
    for rank, group in enumerate(line.group(1).split(" < ")):
        for name in re.findall(r"`([a-z_]+)`", group):
            ranks[name] = rank
    return ranks


def layer_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def package_imports(path: Path) -> list[tuple[str, int]]:
    """Every ``torchrl_mural.*`` module a file imports, anywhere in it (functions and TYPE_CHECKING blocks too)."""
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("torchrl_mural"):
            out.append((node.module, node.lineno))
        elif isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.startswith("torchrl_mural")]
    return out


def test_no_module_imports_a_layer_above_it():
    ranks = drawn_layers()
    found = {
        layer_of("torchrl_mural." + str(p.relative_to(PACKAGE).with_suffix("")).replace("/", "."))
        for p in PACKAGE.rglob("*.py")
    } - {"", "__init__"}
    assert found <= set(ranks), f"layers missing from docs/architecture.md: {sorted(found - set(ranks))}"
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        source = "torchrl_mural." + str(path.relative_to(PACKAGE).with_suffix("")).replace("/", ".")
        src = layer_of(source)
        if src in ("", "__init__"):
            continue
        for target, line in package_imports(path):
            dst = layer_of(target)
            if dst and dst != src and ranks[dst] >= ranks[src]:
                upward.append(f"{path.relative_to(REPO)}:{line} ({src}) imports {target} ({dst})")
    assert not upward, "imports against the layering:\n" + "\n".join(upward)


def test_meta_nml_fits_with_nml_imported_alone():
    code = (
        "import sys, torch\n"
        "from torchrl_mural.nml import MetaNML\n"
        "m = MetaNML(2, hidden_sizes=(8,), num_pool_positives=16, num_pool_negatives=16, num_query_points=4,\n"
        "            adaptation_batch_size=8, outer_batch_size=8, tasks_per_step=2)\n"
        "m.fit(torch.randn(10, 2) + 3, torch.randn(30, 2), num_steps=2)\n"
        "assert m.p_success(torch.zeros(3, 2)).shape == (3,)\n"
        "loaded = sorted({k.split('.')[1] for k in sys.modules if k.startswith('torchrl_mural.')})\n"
        "print(loaded)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert out.stdout.strip() == "['modules', 'nml']", out.stdout
