"""The report stage: self-contained HTML pages with inline SVG figures (``sitcost report``,
pipeline.interfaces.commands.report)."""
