"""The README is short and says what CI runs: its install and test commands, its examples and its tables."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

from benchmarks import report

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")
MAIN_COMMAND = "pip install -c constraints.txt -e . && python train.py"
TEST_COMMAND = 'pip install -c constraints.txt -e ".[test]" && python -m pytest -q'


def bash_lines() -> list[str]:
    blocks = re.findall(r"^```bash\n(.*?)^```", README, flags=re.DOTALL | re.MULTILINE)
    return [line.strip() for block in blocks for line in block.splitlines()]


def test_readme_is_at_most_200_lines():
    assert len(README.splitlines()) <= 200


def test_the_two_commands_are_the_ones_ci_runs():
    assert MAIN_COMMAND in bash_lines() and TEST_COMMAND in bash_lines()
    ci = (ROOT / ".ci" / "run").read_text()
    assert f"{MAIN_COMMAND} --profile tiny" in ci
    assert TEST_COMMAND in ci


def test_the_examples_are_a_gym_make_and_a_make_vec_with_sb3():
    blocks = re.findall(r"^```python\n(.*?)^```", README, flags=re.DOTALL | re.MULTILINE)
    assert any('gym.make("leakgym/PipeInspection-v4"' in b for b in blocks)
    assert any("gym.make_vec(" in b and "from stable_baselines3 import PPO" in b for b in blocks)
    assert all(len(b.splitlines()) <= 12 for b in blocks)  # the imports and ten lines of use


def test_the_environment_table_lists_every_registered_id():
    from leakgym.envs.registry import ENV_TABLE, RECOMMENDED_ENV_ID

    block = README.partition("<!-- environments:start -->")[2].partition("<!-- environments:end -->")[0]
    rows = [line for line in block.splitlines() if line.startswith("| `")]
    assert [row.split("`")[1] for row in rows] == [info.env_id for info in ENV_TABLE]
    assert rows == report.environments_block()[2:]
    assert f"`{RECOMMENDED_ENV_ID}` | recommended" in rows[0]


def _site_pages() -> set[str]:
    """Every page the docs site builds, as its path under the site (``""`` for the home page): the
    pages in ``docs/``, the generated ones and the stubs of pages still to be written."""
    spec = importlib.util.spec_from_file_location("gen_pages", ROOT / "docs" / "gen_pages.py")
    gen_pages = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen_pages)
    names = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md")}
    names |= set(gen_pages.GENERATED) | set(gen_pages.PENDING)
    return {"" if n == "index.md" else n.removesuffix(".md") + "/" for n in names}


def test_readme_links_point_at_files_in_the_tree_or_pages_of_the_site():
    site = report.docs_url()
    assert site == "https://leakgym.readthedocs.io/"  # mkdocs.yml's site_url
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README)
    pages = [t.removeprefix(site) for t in targets if t.startswith(site)]
    files = [t for t in targets if not t.startswith("http")]
    assert pages and files
    missing = [t for t in files if not (ROOT / t).exists()] + [site + p for p in pages if p not in _site_pages()]
    assert not missing, missing
    assert not [t for t in files if t.startswith("docs/")], "link docs pages on the site, not as files"
