"""The paper's tables, transcribed cell by cell from /work/shared/paper/ff-vio-init.tex.

One ``PaperTable`` per table label, its cells as printed (bold dropped): ``"3.22/0.067"``
(a pair: degrees / metres, or gravity / velocity), ``"94.7"``, ``"-"`` (no value), ``"✓"`` /
``"✗"`` (the self-collected table). ``parse_cell`` turns a cell into numbers.
``verify_transcription`` checks every transcribed row against the .tex: the row's cells,
joined by ``&``, must occur in that table's body (spaces and ``\\textbf`` removed), so a typo
here is found, not carried into docs/reproduction.md.

Which of our cells a fitted parameter moves (their ‡) is the calibration registry's
(``ffinit_core/world``: ``fitted_parameters``, ``moved_by``), not a list kept here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

PAPER_TEX = Path("/work/shared/paper/ff-vio-init.tex")
CHECK, CROSS = "✓", "✗"


@dataclass(frozen=True)
class PaperTable:
    """One table as printed: column heads and rows of cells (strings, in the paper's order)."""

    label: str
    title: str
    columns: tuple[str, ...]
    rows: dict[str, tuple[str, ...]]

    def cell(self, row: str, column: str) -> str:
        return self.rows[row][self.columns.index(column)]


def parse_cell(text: str) -> tuple[float | None, ...] | bool:
    """``"3.22/0.067"`` -> (3.22, 0.067); ``"94.7"`` -> (94.7,); ``"-"`` -> (None,);
    ``"✓"`` -> True, ``"✗"`` -> False. Raises ValueError on anything else."""
    text = text.strip()
    if text in (CHECK, CROSS):
        return text == CHECK
    parts = [p.strip() for p in text.split("/")]
    out: list[float | None] = []
    for p in parts:
        if p in ("-", "–", ""):
            out.append(None)
        else:
            out.append(float(p))
    return tuple(out)


def _t(label: str, title: str, columns: tuple[str, ...], rows: dict) -> PaperTable:
    for name, cells in rows.items():
        if len(cells) != len(columns):
            raise ValueError(f"{label} row {name}: {len(cells)} cells for {len(columns)} columns")
    return PaperTable(label, title, columns, rows)


ROOMS = ("room1", "room2", "room3", "room4", "room5", "room6", "Average")
EUROC = ("V1_01", "V1_02", "V1_03", "V2_01", "V2_02", "V2_03", "Average")
SUMMARY_ROWS = ("Win. ATE", "Traj. ATE", "T_tot", "SR")
ABLATION_COLS = (
    "Grav. Lin. (°)", "Vel. Lin. (m/s)", "Scale Lin. (%)", "Scale NL. (%)",
    "Win. ATE (°/m)", "Traj. ATE (°/m)", "T_tot (s)", "SR (%)",
)  # fmt: skip
SELF_COLS = ("Ours (FF)", "Dep.(Const.)", "Dep.(AB)", "Dong-Si", "LC", "sqrtVINS", "DRT")
Y, N = CHECK, CROSS

PAPER: dict[str, PaperTable] = {
    t.label: t
    for t in (
        _t("tab:tumvi_linear", "Linear systems on TUM-VI: gravity (°) / velocity (m/s)", ROOMS, {
            "Dong-Si": ("8.39/0.87", "4.99/0.84", "3.56/0.56", "5.77/0.53", "12.60/1.05",
                        "4.61/0.38", "6.65/0.71"),
            "Dep.(AB)": ("6.72/0.67", "2.75/0.72", "3.14/0.68", "5.07/0.55", "4.33/0.37",
                         "1.78/0.38", "3.96/0.56"),
            "Ours w/o RANSAC": ("3.35/0.32", "3.23/0.49", "2.92/0.55", "2.60/0.33", "3.84/0.26",
                                "1.95/0.41", "2.99/0.39"),
            "Ours": ("3.57/0.33", "3.22/0.48", "2.86/0.55", "2.45/0.31", "3.77/0.28",
                     "1.95/0.41", "2.97/0.39"),
        }),
        _t("tab:euroc_linear", "Linear systems on EuRoC: gravity (°) / velocity (m/s)", EUROC, {
            "Dong-Si": ("2.42/0.43", "10.29/0.75", "7.54/0.79", "2.53/0.33", "7.41/0.58",
                        "7.11/0.63", "6.22/0.59"),
            "Dep.(AB)": ("2.37/0.40", "4.60/0.85", "5.33/0.85", "1.85/0.48", "4.15/0.60",
                         "4.73/0.75", "3.84/0.66"),
            "sqrtVINS": ("2.59/0.24", "3.88/0.63", "5.42/0.50", "4.39/0.29", "6.60/0.51",
                         "1.56/0.21", "4.07/0.40"),
            "DRT": ("2.28/0.29", "4.10/0.60", "6.68/0.52", "1.91/0.21", "3.83/0.31",
                    "3.09/0.51", "3.65/0.41"),
            "Ours w/o RANSAC": ("2.05/0.37", "3.12/0.82", "6.37/0.74", "2.02/0.35", "4.42/0.63",
                                "3.47/0.54", "3.58/0.58"),
            "Ours": ("2.27/0.40", "3.17/0.81", "6.11/0.70", "2.01/0.35", "3.99/0.47",
                     "3.71/0.65", "3.54/0.56"),
        }),
        _t("tab:tumvi_summary", "Overall performance on TUM-VI (5 keyframes, 0.5 s)",
           ("Dong-Si", "Dep.(AB)", "Dep.(Const.)", "Ours (SC)", "Ours (FF)"), {
            "Win. ATE": ("1.14/0.024", "1.11/0.021", "1.14/0.031", "1.04/0.023", "3.22/0.067"),
            "Traj. ATE": ("1.59/0.022", "1.67/0.022", "2.18/0.045", "1.40/0.032", "2.10/0.068"),
            "T_tot": ("2.87", "3.63", "4.66", "1.16", "1.10"),
            "SR": ("74.7", "82.7", "78.7", "92.0", "94.7"),
        }),
        _t("tab:euroc_summary", "Overall performance on EuRoC (5 keyframes, 0.5 s)",
           ("Dong-Si", "Dep.(AB)", "Dep.(Const.)", "sqrtVINS", "DRT", "Ours (SC)", "Ours (FF)"), {
            "Win. ATE": ("1.47/0.024", "1.25/0.020", "1.20/0.026", "1.20/0.022", "1.52/0.031",
                         "1.20/0.020", "3.53/0.034"),
            "Traj. ATE": ("4.30/0.078", "4.07/0.087", "4.01/0.079", "3.48/0.082", "4.44/0.095",
                          "3.82/0.109", "3.14/0.073"),
            "T_tot": ("2.48", "2.87", "3.30", "1.09", "1.07", "1.26", "1.19"),
            "SR": ("67.2", "67.2", "76.6", "73.4", "75.0", "68.8", "81.2"),
        }),
        _t("tab:tumvi_ablation", "Ablation on TUM-VI: K, RANSAC, regional scale, SC",
           ABLATION_COLS, {
            "Pts. 10": ("2.83", "0.35", "38.03", "29.62", "3.05/0.075", "1.83/0.058", "1.10",
                        "86.7"),
            "Pts. 20": ("3.08", "0.40", "41.83", "30.08", "3.35/0.077", "1.96/0.063", "1.03",
                        "89.3"),
            "Pts. 50": ("3.19", "0.39", "43.48", "28.63", "3.46/0.071", "2.15/0.070", "1.08",
                        "89.3"),
            "Pts. 100 (Ours)": ("2.97", "0.39", "42.48", "25.72", "3.22/0.067", "2.10/0.068",
                                "1.10", "94.7"),
            "Pts. 200": ("2.70", "0.39", "42.20", "24.32", "3.00/0.064", "2.01/0.061", "1.26",
                         "88.0"),
            "Pts. 500": ("2.46", "0.37", "41.10", "20.27", "2.69/0.054", "1.98/0.058", "1.26",
                         "86.7"),
            "Pts. 1000": ("2.47", "0.40", "43.50", "21.38", "2.67/0.055", "2.38/0.068", "1.48",
                          "80.0"),
            "w/o RANSAC": ("2.99", "0.39", "42.13", "25.12", "3.22/0.065", "2.14/0.071", "1.05",
                           "88.0"),
            "Global Scale": ("2.89", "0.40", "41.13", "24.87", "3.17/0.066", "2.22/0.067",
                             "1.10", "89.3"),
            "LC (1s)": ("1.25", "0.21", "13.73", "-", "0.81/0.028", "1.46/0.027", "4.71",
                        "40.0"),
            "w/ SC": ("3.21", "0.41", "41.62", "8.80", "1.04/0.023", "1.40/0.032", "1.16",
                      "92.0"),
            "w/o SC": ("4.07", "0.50", "47.15", "-", "1.23/0.026", "1.63/0.035", "2.88", "82.7"),
        }),
        _t("tab:model_ablation_linear", "Feed-forward model on the linear system (TUM-VI): "
           "gravity (°) / velocity (m/s)", ROOMS, {
            "Ours (VGGT)": ("3.57/0.33", "3.22/0.48", "2.86/0.55", "2.45/0.31", "3.77/0.28",
                            "1.95/0.41", "2.97/0.39"),
            "Ours (DAv3)": ("1.84/0.21", "2.32/0.59", "2.21/0.55", "2.29/0.31", "1.53/0.15",
                            "1.36/0.27", "1.92/0.35"),
            "Ours (pi3)": ("2.08/0.25", "1.57/0.34", "2.20/0.43", "1.41/0.15", "2.54/0.22",
                           "1.02/0.24", "1.80/0.27"),
        }),
        _t("tab:self_collected", "Success on the self-collected sequences (2 s window)",
           SELF_COLS, {
            "office_01": (Y, Y, Y, Y, Y, Y, Y),
            "office_02": (Y, Y, Y, Y, Y, Y, Y),
            "printer_01": (Y, N, Y, N, N, N, N),
            "printer_02": (Y, N, N, N, N, N, N),
            "lift_01": (Y, N, N, N, N, Y, Y),
            "lift_02": (Y, N, N, N, N, N, N),
            "outdoor_01": (Y, N, N, Y, N, Y, N),
            "outdoor_02": (Y, Y, N, N, N, N, N),
            "outdoor_03": (Y, Y, Y, N, Y, Y, Y),
            "outdoor_04": (N, N, N, N, N, N, N),
            "SR (%)": ("90", "40", "40", "30", "30", "50", "40"),
        }),
        _t("tab:window_ablation", "Window length (TUM-VI)", ("Win. (s)",) + ABLATION_COLS, {
            "Ours (SC) 0.5": ("0.5", "3.21", "0.41", "41.62", "8.80", "1.04/0.023", "1.40/0.032",
                              "1.16", "92.0"),
            "Ours (SC) 1.0": ("1.0", "1.66", "0.30", "27.63", "9.03", "1.34/0.045", "1.09/0.029",
                              "1.69", "93.3"),
            "Ours (SC) 1.5": ("1.5", "1.03", "0.20", "20.18", "9.93", "1.30/0.062", "1.27/0.027",
                              "2.62", "94.7"),
            "Ours (SC) 2.0": ("2.0", "0.68", "0.20", "18.77", "10.07", "1.13/0.089",
                              "1.22/0.037", "4.41", "97.3"),
            "Ours (FF) 0.5": ("0.5", "2.97", "0.39", "42.48", "25.72", "3.22/0.067",
                              "2.10/0.068", "1.10", "94.7"),
            "Ours (FF) 1.0": ("1.0", "1.59", "0.29", "23.38", "11.78", "1.96/0.071",
                              "1.36/0.036", "1.94", "98.7"),
            "Ours (FF) 1.5": ("1.5", "1.29", "0.25", "18.98", "11.92", "1.79/0.102",
                              "1.20/0.027", "3.10", "100.0"),
            "Ours (FF) 2.0": ("2.0", "1.09", "0.29", "21.83", "13.35", "1.69/0.152",
                              "1.21/0.036", "4.13", "100.0"),
        }),
        _t("tab:pi3_ablation", "Ablation with pi3 (TUM-VI)", ABLATION_COLS, {
            "Pts. 20": ("2.04", "0.28", "35.48", "23.13", "2.22/0.046", "1.54/0.038", "1.07",
                        "96.0"),
            "Pts. 50": ("2.02", "0.26", "29.32", "18.90", "2.23/0.047", "1.65/0.042", "1.07",
                        "92.0"),
            "Pts. 100": ("1.80", "0.27", "26.82", "20.68", "2.00/0.050", "1.81/0.054", "1.05",
                         "92.0"),
            "Pts. 200": ("1.77", "0.26", "21.73", "27.50", "1.97/0.051", "1.91/0.054", "1.07",
                         "89.3"),
            "Pts. 500": ("1.79", "0.26", "23.30", "19.30", "1.94/0.053", "2.31/0.079", "1.11",
                         "89.3"),
            "Pts. 1000": ("1.40", "0.18", "25.67", "19.70", "1.50/0.043", "2.07/0.060", "2.15",
                          "93.3"),
            "w/o RANSAC": ("1.85", "0.27", "35.90", "31.30", "1.99/0.048", "1.75/0.053", "1.06",
                           "90.7"),
            "Global Scale": ("1.91", "0.27", "28.08", "21.05", "2.11/0.050", "1.77/0.049",
                             "1.07", "92.0"),
        }),
    )
}  # fmt: skip

def _table_body(tex: str, label: str) -> str:
    """The text between ``\\label{label}`` and the next ``\\end{tabular``, normalized."""
    start = tex.index("\\label{" + label + "}")
    end = tex.index("\\end{tabular", start)
    body = tex[start:end]
    body = re.sub(r"\\textbf\{([^{}]*)\}", r"\1", body)
    return re.sub(r"\s+", "", body)


def verify_transcription(tex_path: Path = PAPER_TEX) -> tuple[int, list[str]]:
    """(rows checked, problems): every transcribed row must occur in its table in the .tex."""
    tex = tex_path.read_text()
    problems, checked = [], 0
    for table in PAPER.values():
        try:
            body = _table_body(tex, table.label)
        except ValueError:
            problems.append(f"{table.label}: not found in {tex_path}")
            continue
        for name, cells in table.rows.items():
            want = "&".join(
                c.replace(CHECK, "\\cmark").replace(CROSS, "\\xmark").replace(" ", "")
                for c in cells
            )
            checked += 1
            if want not in body:
                problems.append(f"{table.label} row {name!r}: {want} not in the .tex")
    return checked, problems
