"""Sphinx configuration: the user guide, the tutorial (myst-nb) and the API reference (numpydoc).

Build: ``python -m pip install ".[docs]" && python -m sphinx -W -b html docs docs/_build/html``.
"""

import pdebact

project = "pdebact"
author = "pdebact developers"
release = version = pdebact.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_nb",
]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "images/README*", "**.ipynb_checkpoints"]
default_role = "py:obj"  # `name` in a docstring links to it where Sphinx knows it

autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc Parameters sections carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3
nb_execution_mode = "force"  # the tutorial runs at every build (≈ 45 s), its pictures current
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_in_temp = True  # the runs it makes go to a temporary folder

html_theme = "alabaster"
html_static_path: list[str] = []
