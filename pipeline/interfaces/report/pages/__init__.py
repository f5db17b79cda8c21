"""The report's page builders, one module per page: each returns a complete HTML document."""

from pipeline.interfaces.report.pages.arc import arc_page
from pipeline.interfaces.report.pages.arcs import arcs_page
from pipeline.interfaces.report.pages.benefit import benefit_page
from pipeline.interfaces.report.pages.costs import costs_page
from pipeline.interfaces.report.pages.dataset import dataset_page
from pipeline.interfaces.report.pages.day import day_page
from pipeline.interfaces.report.pages.grid import grid_page
from pipeline.interfaces.report.pages.index import index_page
from pipeline.interfaces.report.pages.recovery import recovery_page
from pipeline.interfaces.report.pages.routes import routes_page
from pipeline.interfaces.report.pages.traces import trace_page, traces_page
from pipeline.interfaces.report.pages.weights import weights_page
from pipeline.interfaces.report.pages.windows import windows_page

__all__ = [
    "arc_page",
    "arcs_page",
    "benefit_page",
    "costs_page",
    "dataset_page",
    "day_page",
    "grid_page",
    "index_page",
    "recovery_page",
    "routes_page",
    "trace_page",
    "traces_page",
    "weights_page",
    "windows_page",
]
