"""Write the validation notebooks, one per script: ``python -m validation.make_notebooks``.

Each notebook runs its script at a size chosen in its first cell (``QUICK = True`` by default, as
CI runs them), prints the table and shows the figure. Keeping the source here keeps the notebooks
reviewable as code and free of stale outputs.
"""

from __future__ import annotations

from pathlib import Path

import nbformat

HERE = Path(__file__).resolve().parent / "notebooks"

RUN = "res = module.run(quick=QUICK, out=OUT)\n"
TOPICS = {
    "bramson": ("Bramson's lag and the discrete front speed",
                RUN + "show(res['lag'])\nshow(res['dispersion'])"),
    "front_speed": ("Front speed against C0 (paper Fig. velocity)", RUN + "show(res)"),
    "roughness": ("Front roughness and growth exponents (paper Fig. stats)", RUN + "show(res)"),
    "work_precision": ("What accuracy costs in time (CPU seconds)",
                       RUN + "show(res['nb'])\n"
                       "show([{k: r[k] for k in ('strategy', 'dx', 'dt', 'tolerance', 'n', "
                       "'speed', 'speed_se', 'cpu_s', 'cg_iterations_per_solve', 'error', "
                       "'error_se', 'mf_error_estimate')} for r in res['snb']])\n"
                       "show(res['agents'])\n"
                       "show([{k: r[k] for k in ('phase', 'tolerance', 'horizon', 'n_cells', "
                       "'ids_match', 'rms_dr', 'max_dr', 'rms_dtheta', 'cpu_s', 'substeps')} "
                       "for r in res['colony']])"),
    "morphology": ("Colony morphology of the continuum models (paper Fig. snapshot)",
                   RUN + "show([{k: r[k] for k in ('row', 'model', 'C0', 'D_B', 't_final', "
                   "'roughness', 'roughness_se', 'perimeter_ratio', 'perimeter_ratio_se', "
                   "'front_width', 'front_width_se')} for r in res])"),
    "brunet_derrida": ("Brunet–Derrida speed of noisy pulled fronts (1-D strip)",
                       RUN + "show([{k: r[k] for k in ('mu', 'N', 'lnN', 'speed', 'speed_se', "
                       "'deficit', 'bd_deficit', 'bd_resummed', 'next_order', 'ratio_to_bd')} "
                       "for r in res])"),
    "agents_nutrient": ("Agent colonies against C0 (paper Figs. 1–3)",
                        RUN + "show(res['rows'])\nshow([res['fit']])\n"
                        "from IPython.display import Image, display\n"
                        "display(Image(filename=os.path.join(OUT, "
                        "'agents_nutrient_colonies.png')))"),
    "agents_diffusion": ("Agent colonies against the nutrient diffusivity (paper Fig. 4)",
                         RUN + "show([r for r in res['rows'] if r['t'] == res['rows'][-1]['t']])"),
    "comparison": ("Agent-based and continuum models side by side", RUN + "show(res)"),
}  # fmt: skip


def notebook(title: str, module: str, body: str) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_markdown_cell(
            f"# {title}\n\nRuns `validation.{module}` (see its docstring and "
            "`validation/README.md`). Set `QUICK = False` for the full size."
        ),
        nbformat.v4.new_code_cell(
            "import importlib\nimport os\nimport sys\n\n"
            "sys.path.insert(0, os.path.abspath(os.path.join(os.getcwd(), '..', '..')))\n"
            "QUICK = os.environ.get('PDEBACT_FULL') != '1'\n"
            "OUT = os.environ.get('PDEBACT_VALIDATION_OUT', 'results')\n"
            f"module = importlib.import_module('validation.{module}')\n"
            "def show(rows):\n"
            "    keys = list(rows[0])\n"
            "    print('  '.join(keys))\n"
            "    for r in rows:\n"
            "        print('  '.join(f'{r[k]:.4g}' if isinstance(r[k], float) else str(r[k])"
            " for k in keys))"
        ),
        nbformat.v4.new_code_cell(body),
        nbformat.v4.new_code_cell(
            f"from IPython.display import Image\nImage(filename=os.path.join(OUT, '{module}.png'))"
        ),
    ]
    for k, cell in enumerate(nb.cells):  # stable ids: regenerating changes nothing
        cell["id"] = f"{module}-{k}"
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    return nb


def main() -> None:
    HERE.mkdir(exist_ok=True)
    for name, (title, body) in TOPICS.items():
        nbformat.write(notebook(title, name, body), HERE / f"{name}.ipynb")


if __name__ == "__main__":
    main()
