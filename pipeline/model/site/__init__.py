"""A world spec from a site's own files: a nav2_route GeoJSON route graph and, optionally, its
map-server map (YAML + PGM).

- graph.py: the graph as nav2_route's GeoJSON loader reads it;
- mapfile.py: the map as nav2's map_server classifies its cells, and what it says of the arcs;
- shapes.py: nodes and edges to places and arcs (merged nodes, skip edges split into chains,
  self-loops set aside; crossings, small angles and short arcs reported);
- build.py: the world spec, with what the import changed recorded in it;
- limits.py: how large a site the import takes on, checked before anything is allocated.

Errors are SiteFileError, one line naming the file and the fault.
"""

from pipeline.model.site.build import EXTRA_KEYS, SiteImport, import_site, site_world, world_text
from pipeline.model.site.graph import GraphEdge, GraphNode, RouteGraph, parse_graph, read_graph
from pipeline.model.site.limits import ImportLimits
from pipeline.model.site.mapfile import SiteMap, arc_sides, map_warnings, read_map, read_pgm

__all__ = [
    "EXTRA_KEYS",
    "GraphEdge",
    "GraphNode",
    "ImportLimits",
    "RouteGraph",
    "SiteImport",
    "SiteMap",
    "arc_sides",
    "import_site",
    "map_warnings",
    "parse_graph",
    "read_graph",
    "read_map",
    "read_pgm",
    "site_world",
    "world_text",
]
