"""Comparison reports: statistics, figures, tables and the HTML/Markdown builder.

``build_report(run_dir)`` turns a run folder (``runs/<study>/``) into ``reports/<study>/``.

The builder is imported on first use, so that ``python -m robustlab.report.coverage`` (or any
other module of the package run as a script) does not import itself twice.
"""

__all__ = ["build_report"]


def __getattr__(name: str):
    if name == "build_report":
        from robustlab.report.builder import build_report

        return build_report
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
