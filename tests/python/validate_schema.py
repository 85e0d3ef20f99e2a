"""Validates a graph YAML file against a JSON Schema printed by `ferroflow
schema`, with the `jsonschema` package (an independent validator).

Usage: validate_schema.py SCHEMA.json GRAPH.yaml
Prints one line per violation and exits 1 if there is any, 0 otherwise.
"""

import json
import sys

import jsonschema
import yaml


def main(schema_path, graph_path):
    with open(schema_path) as f:
        schema = json.load(f)
    with open(graph_path) as f:
        graph = yaml.safe_load(f)
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(graph), key=lambda e: list(e.path))
    for e in errors:
        print("/".join(str(p) for p in e.path) + ": " + e.message)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
