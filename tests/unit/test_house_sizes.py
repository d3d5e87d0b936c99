"""The house's rooms stay small enough to read (issue 18): no source file over ~500 lines, no class over ~300.
One test per package, each self-contained, so that the checks of several packages sit side by side."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_learning_files_and_classes_are_house_sized():
    """supervisor/learning: every module <= 500 lines and every class <= 300 (measured with ast), and every
    module says in its docstring what it is for."""
    import ast

    too_big = []
    for path in sorted((REPO / "supervisor" / "learning").rglob("*.py")):
        text = path.read_text()
        name = path.relative_to(REPO)
        if len(text.splitlines()) > 500:
            too_big.append(f"{name}: {len(text.splitlines())} lines (> 500)")
        tree = ast.parse(text)
        if not ast.get_docstring(tree):
            too_big.append(f"{name}: no module docstring")
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > 300:
                too_big.append(f"{name}:{node.lineno} class {node.name}: {node.end_lineno - node.lineno + 1} lines "
                               "(> 300)")
    assert not too_big, "\n".join(too_big)


def test_link_files_and_classes_are_house_sized():
    """supervisor/link: every module <= 500 lines and every class <= 300 (measured with ast), and every
    module says in its docstring what it is for."""
    import ast

    too_big = []
    paths = sorted((REPO / "supervisor" / "link").rglob("*.py"))
    assert paths, "supervisor/link/ is not a package of rooms"
    for path in paths:
        text = path.read_text()
        name = path.relative_to(REPO)
        if len(text.splitlines()) > 500:
            too_big.append(f"{name}: {len(text.splitlines())} lines (> 500)")
        tree = ast.parse(text)
        if not ast.get_docstring(tree):
            too_big.append(f"{name}: no module docstring")
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > 300:
                too_big.append(f"{name}:{node.lineno} class {node.name}: {node.end_lineno - node.lineno + 1} lines "
                               "(> 300)")
    assert not too_big, "\n".join(too_big)


def test_mission_files_and_classes_are_house_sized():
    """mission: every module <= 500 lines and every class <= 300 (measured with ast), and every module says in its
    docstring what it is for."""
    import ast

    too_big = []
    paths = sorted((REPO / "mission").rglob("*.py"))
    assert len(paths) > 20, "mission/ not found"
    for path in paths:
        text = path.read_text()
        name = path.relative_to(REPO)
        if len(text.splitlines()) > 500:
            too_big.append(f"{name}: {len(text.splitlines())} lines (> 500)")
        tree = ast.parse(text)
        if not ast.get_docstring(tree):
            too_big.append(f"{name}: no module docstring")
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > 300:
                too_big.append(f"{name}:{node.lineno} class {node.name}: {node.end_lineno - node.lineno + 1} lines "
                               "(> 300)")
    assert not too_big, "\n".join(too_big)


def test_sim_core_and_autopilot_files_and_classes_are_house_sized():
    """sim_bridge's batch simulator and cascade (core, batch_state, kernel, autopilot, attitude, shaping): every
    module <= 500 lines and every class <= 300 (measured with ast), and every module says what it is for."""
    import ast

    too_big = []
    for stem in ("core", "batch_state", "kernel", "autopilot", "attitude", "shaping"):
        path = REPO / "sim_bridge" / f"{stem}.py"
        text = path.read_text()
        name = path.relative_to(REPO)
        if len(text.splitlines()) > 500:
            too_big.append(f"{name}: {len(text.splitlines())} lines (> 500)")
        tree = ast.parse(text)
        if not ast.get_docstring(tree):
            too_big.append(f"{name}: no module docstring")
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > 300:
                too_big.append(f"{name}:{node.lineno} class {node.name}: {node.end_lineno - node.lineno + 1} lines "
                               "(> 300)")
    assert not too_big, "\n".join(too_big)
