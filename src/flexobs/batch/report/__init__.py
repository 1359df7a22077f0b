"""``flexobs report``: the shipped experiments, the paper's figures and tables, one Markdown
file (``markdown.make_report``; tables, findings and figures in their own modules)."""

from flexobs.batch.report.findings import Finding, robot_findings, simulation_findings
from flexobs.batch.report.markdown import ReportResult, make_report
from flexobs.batch.report.tables import (
    PAPER_ROBOT,
    PAPER_TABLE7,
    experiments_folder,
    robot_markdown,
    summarise,
    table7_markdown,
)

__all__ = [
    "PAPER_TABLE7",
    "PAPER_ROBOT",
    "Finding",
    "ReportResult",
    "make_report",
    "experiments_folder",
    "summarise",
    "simulation_findings",
    "robot_findings",
    "table7_markdown",
    "robot_markdown",
]
