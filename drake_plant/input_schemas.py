"""JSON Schemas of the files a user writes: scenario files and campaign files.

Generated from the pydantic models that read them (:class:`drake_plant.scenario.ScenarioFile`,
:class:`drake_plant.evaluation.campaign_file.CampaignFile`) and shipped in
``drake_plant/schemas/``, so an editor checks and completes keys while a file is written
(Even Better TOML / taplo: a first line ``#:schema PATH-OR-URL``). One file is checked
alone, before ``extends`` merges it with another: a key a merged file must have (the
program, an obstacle's material) is required there by the loader, not by the schema.

``python -m drake_plant.input_schemas`` rewrites the shipped files; a test keeps them equal
to the models.
"""

import json
from pathlib import Path

__all__ = ["SCHEMA_DIR", "input_schemas", "main"]

#: The folder of the shipped schemas (package data).
SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"


def _per_file(schema: dict, keep: dict[str, tuple[str, ...]]) -> dict:
    """A schema of one file before ``extends``: ``required`` only where ``keep`` says
    (definition name -> required keys kept; the top level is ``""``)."""
    out = json.loads(json.dumps(schema))
    for name, node in [("", out), *out.get("$defs", {}).items()]:
        required = [k for k in node.get("required", []) if k in keep.get(name, ())]
        node.pop("required", None)
        if required:
            node["required"] = required
    return out


def input_schemas() -> dict[str, dict]:
    """File name -> JSON Schema of the scenario and the campaign file."""
    from drake_plant.evaluation.campaign_file import campaign_json_schema
    from drake_plant.scenario import scenario_json_schema

    return {
        # tables merge by key and obstacles by name under extends; moves are replaced whole
        "scenario.schema.json": _per_file(scenario_json_schema(),
                                          {"Move": ("kind",), "Obstacle": ("name",)}),
        "campaign.schema.json": _per_file(campaign_json_schema(), {
            "": ("campaign",), "_CampaignTable": ("scenario",), "_FactorTable": ("key",)}),
    }


def text_of(schema: dict) -> str:
    """The file text of a schema (as shipped)."""
    return json.dumps(schema, indent=2) + "\n"


def main() -> None:
    """Write the schemas into :data:`SCHEMA_DIR`."""
    for name, schema in input_schemas().items():
        (SCHEMA_DIR / name).write_text(text_of(schema))
        print(SCHEMA_DIR / name)


if __name__ == "__main__":
    main()
