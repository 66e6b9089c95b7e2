"""Every rssiloc JSON Schema parses under Foxglove Studio's JSON Schema parser, and validates what it validated before.

The parser is a faithful port of `parseJsonSchema` (foxglove/studio, packages/mcap-support/src/parseJsonSchema.ts;
the Lichtblick fork's is the same but reads an integer as float64): the rules that decide whether Studio keeps or
drops a topic ("Error in topic ..."), in the order the TypeScript applies them. A field with an array `oneOf` whose
alternatives all have a numeric `const` is an enum; otherwise its `type` must be one name of boolean, string (no
contentEncoding or base64), number, integer, object (whose schema is parsed the same way: it must have `type: object`
and `properties`, `Object.entries(undefined)` is a TypeError) or array (whose `items` has one of those type names);
anything else, `null` and a type array included, is an error. Keywords the parser does not read (required, allOf,
anyOf of a field it never reaches, unevaluatedProperties, bounds, patterns) are ignored, as in Studio.

The contract: the schema files (jsonschema_of) accept and reject the same documents as msgspec's own schema of each
Struct (msgspec_schema_of, the files before) under the reference validator, and as rssiloc's decoder, over a corpus
of valid messages, random field values, removed and added fields.
"""

from __future__ import annotations

import functools
import json
from typing import Any

import jsonschema
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rssiloc.schemas import export
from rssiloc.schemas.messages import BY_NAME, MESSAGES
from rssiloc.schemas.validation import MessageError, decode, encode, jsonschema_of, msgspec_schema_of
from rssiloc.services.runtime.foxglove.plot import REGION_STATS_SCHEMA
from tests.support.message_strategies import field_values, json_values, message

IDS = [cls.__name__ for cls in MESSAGES]
CORPUS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


class FoxgloveSchemaError(ValueError):
    """What parseJsonSchema throws (an Error, or the TypeError of Object.entries(undefined))."""


def parse_json_schema(root: dict[str, Any], root_type: str, integer: str = "uint32") -> dict[str, list[dict[str, Any]]]:
    """Studio's datatypes of `root`: {type name: [field definitions]}; FoxgloveSchemaError where Studio throws.
    `integer="float64"` is Lichtblick's reading of an integer."""
    datatypes: dict[str, list[dict[str, Any]]] = {}

    def add_fields(schema: Any, type_name: str, key_path: list[str]) -> None:
        fields: list[dict[str, Any]] = []
        if not isinstance(schema, dict) or schema.get("type") != "object":
            got = schema.get("type") if isinstance(schema, dict) else None
            raise FoxgloveSchemaError(f'Expected "type": "object" for schema {type_name}, got {json.dumps(got)}')
        props = schema.get("properties")
        if not isinstance(props, dict):  # Object.entries(undefined) throws; of a string it would iterate characters
            raise FoxgloveSchemaError(f"{type_name}: Cannot convert undefined or null to object")
        for name, field in props.items():
            where = ".".join([*key_path, name])
            one_of = field.get("oneOf") if isinstance(field, dict) else None
            if isinstance(one_of, list):
                if all(isinstance(alt, dict) and isinstance(alt.get("const"), int | float)
                       and not isinstance(alt.get("const"), bool) for alt in one_of):
                    fields += [{"name": alt.get("title"), "type": "uint32", "isConstant": True,
                                "value": alt["const"]} for alt in one_of]
                    fields.append({"name": name, "type": "uint32"})
                    continue
                raise FoxgloveSchemaError(f"Unsupported type for {where}: oneOf alternatives must have number values")
            kind = field.get("type")
            if kind == "boolean":
                fields.append({"name": name, "type": "bool"})
            elif kind == "string":
                encoding = field.get("contentEncoding")
                if encoding is None:
                    fields.append({"name": name, "type": "string"})
                elif encoding == "base64":
                    fields.append({"name": name, "type": "uint8", "isArray": True})
                else:
                    raise FoxgloveSchemaError(f"Unsupported contentEncoding {json.dumps(encoding)} in {where}")
            elif kind == "number":
                fields.append({"name": name, "type": "float64"})
            elif kind == "integer":
                fields.append({"name": name, "type": integer})
            elif kind == "object":
                nested = f"{type_name}.{name}"
                add_fields(field, nested, [*key_path, name])
                fields.append({"name": name, "type": nested, "isComplex": True})
            elif kind == "array":
                item = field.get("items")
                if not isinstance(item, dict):  # itemSchema.type of undefined throws
                    raise FoxgloveSchemaError(f"{where}: Cannot read properties of undefined (reading 'type')")
                item_kind = item.get("type")
                if item_kind in ("boolean", "string", "number", "integer"):
                    if item_kind == "string" and item.get("contentEncoding") is not None:
                        raise FoxgloveSchemaError(f"Unsupported contentEncoding for array item {where}")
                    scalar = {"boolean": "bool", "string": "string", "number": "float64", "integer": integer}
                    fields.append({"name": name, "type": scalar[item_kind], "isArray": True})
                elif item_kind == "object":
                    nested = f"{type_name}.{name}"
                    add_fields(item, nested, [*key_path, name])
                    fields.append({"name": name, "type": nested, "isComplex": True, "isArray": True})
                else:
                    raise FoxgloveSchemaError(f"Unsupported type {json.dumps(item_kind)} for array item {where}")
            else:  # "null", a type array, no type at all (JSON.stringify(undefined) is undefined)
                shown = json.dumps(kind, separators=(",", ":")) if "type" in field else "undefined"
                raise FoxgloveSchemaError(f"Unsupported type {shown} for {where}")
        datatypes[type_name] = fields

    add_fields(root, root_type, [])
    return datatypes


# -- the port says what Studio says -----------------------------------------------------------------------------
def test_the_port_rejects_what_the_issue_saw_studio_reject() -> None:
    """The schema files before (a type array, as Studio reported; msgspec's anyOf; counters without properties)."""
    with pytest.raises(FoxgloveSchemaError, match=r'Unsupported type \["number","null"\] for iteration_error'):
        parse_json_schema({"type": "object", "properties": {"iteration_error": {"type": ["number", "null"]}}}, "E")
    with pytest.raises(FoxgloveSchemaError, match=r"^Unsupported type undefined for iteration_error$"):
        parse_json_schema(msgspec_schema_of(BY_NAME["Estimate"]), "Estimate")
    bare = msgspec_schema_of(BY_NAME["ServiceStatus"])
    del bare["properties"]["version"]  # leave only the map
    with pytest.raises(FoxgloveSchemaError, match=r"^ServiceStatus\.counters: Cannot convert undefined"):
        parse_json_schema(bare, "ServiceStatus")
    enum = {"type": "object", "properties": {"k": {"oneOf": [{"title": "A", "const": 1}, {"title": "B", "const": 2}]}}}
    assert parse_json_schema(enum, "T")["T"][-1] == {"name": "k", "type": "uint32"}


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
def test_every_schema_file_parses_in_studio_and_lichtblick(cls: type) -> None:
    schema = json.loads(export.schema_path(cls).read_text())
    assert schema == json.loads(export.render(cls))  # the file is up to date
    for integer in ("uint32", "float64"):
        datatypes = parse_json_schema(schema, cls.__name__, integer)
        declared = {f["name"] for f in datatypes[cls.__name__]}
        assert set(schema["required"]) <= declared  # every field a message always has is plottable
        nullable = set(schema.get("allOf", [{}])[0].get("properties", {}))
        assert declared | nullable == set(msgspec_schema_of(cls)["properties"])  # nothing lost, nothing invented
    assert "anyOf" not in json.dumps(schema["properties"])  # no nullable field left where Studio reads


def test_status_counters_parse_as_an_empty_struct() -> None:
    datatypes = parse_json_schema(json.loads(export.schema_path(BY_NAME["ServiceStatus"]).read_text()), "ServiceStatus")
    assert datatypes["ServiceStatus.counters"] == []


def test_the_region_stats_plot_schema_parses() -> None:
    datatypes = parse_json_schema(REGION_STATS_SCHEMA, REGION_STATS_SCHEMA["title"])
    assert {"radius95_m", "semi_major95_m", "semi_minor95_m"} <= {f["name"] for f in datatypes[
        REGION_STATS_SCHEMA["title"]]}


# -- ... and validates what it validated before -----------------------------------------------------------------
@functools.cache
def _validators(cls: type) -> tuple[jsonschema.Draft202012Validator, jsonschema.Draft202012Validator]:
    return (jsonschema.Draft202012Validator(jsonschema_of(cls)),
            jsonschema.Draft202012Validator(msgspec_schema_of(cls)))


def _verdicts(cls: type, doc: Any) -> tuple[bool, bool, bool]:
    new_schema, old_schema = _validators(cls)
    new, old = new_schema.is_valid(doc), old_schema.is_valid(doc)
    try:
        decode(cls, json.dumps(doc))
        ours = True
    except MessageError:
        ours = False
    return new, old, ours


def _integral_float(doc: Any) -> bool:
    """A float like 3.0 anywhere: JSON Schema counts it an integer, rssiloc's decoder (integer literals only) not."""
    if isinstance(doc, float):
        return doc.is_integer()
    if isinstance(doc, dict):
        return any(_integral_float(v) for v in doc.values())
    if isinstance(doc, list):
        return any(_integral_float(v) for v in doc)
    return False


def _newline_end(doc: Any) -> bool:
    """A string ending in a newline: Python's re.search lets `^..$` match it (jsonschema), ECMA-262 and msgspec not."""
    if isinstance(doc, str):
        return doc.endswith("\n")
    if isinstance(doc, dict):
        return any(_newline_end(k) or _newline_end(v) for k, v in doc.items())
    if isinstance(doc, list):
        return any(_newline_end(v) for v in doc)
    return False


@pytest.mark.parametrize("cls", MESSAGES, ids=IDS)
@CORPUS
@given(data=st.data())
def test_same_verdicts_on_mutated_messages(cls: type, data: st.DataObject) -> None:
    doc = json.loads(encode(data.draw(message(cls))))
    op = data.draw(st.sampled_from(["keep", "replace", "null", "drop", "add"]))
    name = data.draw(st.sampled_from(sorted(doc)))
    if op == "replace":
        doc[name] = data.draw(field_values)
    elif op == "null":
        doc[name] = None
    elif op == "drop":
        del doc[name]
    elif op == "add":
        doc[data.draw(st.sampled_from([f"{name}_", name.upper(), "extra"]))] = data.draw(json_values)
    new, old, ours = _verdicts(cls, doc)
    assert new == old, doc
    if op == "keep":
        assert new and ours
    elif not (_integral_float(doc) or _newline_end(doc)):
        assert new == ours, doc
