"""The Sphinx documentation covers the public API and every page in docs/ (CI builds it with
warnings as errors: ``python -m sphinx -W -b html docs docs/_build/html``)."""

import re
from pathlib import Path

import pdebact

DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_api_reference_lists_every_public_name():
    api = (DOCS / "api.rst").read_text()
    documented = set(re.findall(r"^\.\. auto\w+:: pdebact\.(\w+)\s*$", api, re.M))
    missing = [n for n in pdebact.__all__ if n not in documented]
    assert not missing, f"docs/api.rst does not document {missing}"


def test_every_page_is_in_the_toctree():
    index = (DOCS / "index.md").read_text()
    toc = re.search(r"```\{toctree\}(.*?)```", index, re.S).group(1)
    entries = {ln.strip() for ln in toc.splitlines() if ln.strip() and not ln.startswith(":")}
    pages = {p.stem for p in DOCS.glob("*.md") if p.stem != "index"}
    pages |= {p.stem for p in DOCS.glob("*.ipynb")} | {p.stem for p in DOCS.glob("*.rst")}
    assert pages == entries
