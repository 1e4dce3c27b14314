"""The package has no import circle (tools/imports.py, read from the source)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("imports_tool", ROOT / "tools" / "imports.py")
imports = importlib.util.module_from_spec(spec)
spec.loader.exec_module(imports)


def test_no_module_or_folder_of_the_package_imports_one_that_imports_it(capsys):
    assert imports.main(["--check"]) == 0, capsys.readouterr().err
    graph = imports.module_graph(ROOT / "sb3_corridor")
    # the settings are resolved below the tools that use them, never the other way round
    assert "sb3_corridor.training.settings" in graph["sb3_corridor.tuning.objective"]
    assert not any(
        t.startswith("sb3_corridor.tuning") for t in graph["sb3_corridor.training.settings"]
    )


def test_a_circle_through_a_lazy_import_is_found(tmp_path, capsys):
    pkg = tmp_path / "sb3_corridor"
    (pkg / "a").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "__init__.py").write_text("")
    (pkg / "a" / "one.py").write_text("from sb3_corridor.b import two\n")
    (pkg / "b.py").write_text("def f():\n    from sb3_corridor.a.one import x\n")
    assert imports.main(["--check", "--root", str(pkg)]) == 1
    assert "import circle: sb3_corridor.a.one <-> sb3_corridor.b" in capsys.readouterr().err
