#!/usr/bin/env python3
"""Load a Lanelet2 OSM file with the real Lanelet2 library and report what it found.

Usage: lanelet2_check.py FILE.osm LAT LON
Prints one JSON object: line strings, lanelets, load errors, routing-graph validity errors, and
how many lanelets have a successor in the routing graph. Exits 0 if it could load the file.
"""
import json
import sys

import lanelet2
from lanelet2.io import Origin
from lanelet2.projection import UtmProjector


def main() -> int:
    path, lat, lon = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    projector = UtmProjector(Origin(lat, lon))
    lanelet_map, load_errors = lanelet2.io.loadRobust(path, projector)
    rules = lanelet2.traffic_rules.create(
        lanelet2.traffic_rules.Locations.Germany, lanelet2.traffic_rules.Participants.Vehicle
    )
    graph = lanelet2.routing.RoutingGraph(lanelet_map, rules)
    validity = graph.checkValidity()
    with_successor = sum(1 for ll in lanelet_map.laneletLayer if len(graph.following(ll)) > 0)
    print(
        json.dumps(
            {
                "linestrings": len(lanelet_map.lineStringLayer),
                "lanelets": len(lanelet_map.laneletLayer),
                "points": len(lanelet_map.pointLayer),
                "load_errors": [str(e) for e in load_errors],
                "validity_errors": [str(e) for e in validity],
                "lanelets_with_successor": with_successor,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
