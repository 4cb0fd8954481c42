"""Reports of runs: figures (:mod:`.plots`), the HTML page (:mod:`.html`), one-command
reproductions of the paper's presets (:mod:`.reproduce`), the robustness study (:mod:`.robustness`)
and animations (:mod:`.animate`).

The names other modules use are re-exported here: ``from flatform.report import reproduce``.
:mod:`.plots` (matplotlib) is imported only when a figure is drawn.
"""

from __future__ import annotations

from .animate import animate, find_result
from .html import analysis_summary, render_html_report, render_reproduction_html, write_html_report, write_index
from .reproduce import ERROR_GROWTH_LIMIT, analyze_safely, error_growing, reproduce, rewrite_report, write_reproduction
from .robustness import reproduce_robustness, run_robustness

__all__ = [
    "ERROR_GROWTH_LIMIT",
    "analysis_summary",
    "analyze_safely",
    "error_growing",
    "animate",
    "find_result",
    "render_html_report",
    "render_reproduction_html",
    "reproduce",
    "reproduce_robustness",
    "rewrite_report",
    "run_robustness",
    "write_html_report",
    "write_index",
    "write_reproduction",
]
