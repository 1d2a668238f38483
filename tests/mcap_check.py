"""Reads an MCAP file with the `mcap` Python package (an implementation independent of the
Rust crate that wrote it): every message of every channel, decompressed, counted by topic.
Every message of a `foxglove.*` channel is validated with the `jsonschema` package against
Foxglove's published schema (`shared/recording/schemas/foxglove/`), and the schema the file
carries must be that one; every `/tf` quaternion must be unit (a viewer draws rotations). Prints JSON: `counts` (messages per topic), `schema_valid`
(messages validated per topic), `schema_invalid` (per topic: how many, the first errors),
`frames` (`/tf` transforms per child frame).
Exit 3 if a package is not installed, 1 if the file is bad."""
import json
import pathlib
import sys

try:
    from mcap.reader import make_reader
    import jsonschema
except ImportError as e:
    print(f"a Python package is missing ({e}); pip install mcap jsonschema", file=sys.stderr)
    sys.exit(3)

OFFICIAL = pathlib.Path(__file__).resolve().parent.parent / "shared/recording/schemas/foxglove"

validators = {}


def validator(schema):
    """The validator of the official schema `schema` names; exits 1 if the file's differs."""
    if schema.id not in validators:
        official = json.loads((OFFICIAL / (schema.name.split(".", 1)[1] + ".json")).read_text())
        if json.loads(schema.data) != official:
            print(f"schema {schema.name} in the file is not Foxglove's published one", file=sys.stderr)
            sys.exit(1)
        validators[schema.id] = jsonschema.Draft7Validator(official)
    return validators[schema.id]


counts, valid, invalid, frames = {}, {}, {}, {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        if schema is None:
            print(f"channel {channel.topic} has no schema", file=sys.stderr)
            sys.exit(1)
        topic = channel.topic
        counts[topic] = counts.get(topic, 0) + 1
        if schema.name.startswith("foxglove.") and schema.encoding == "jsonschema":
            value = json.loads(message.data)
            errors = [e.message for e in validator(schema).iter_errors(value)]
            if schema.name == "foxglove.FrameTransforms" and not errors:
                # Valid, but a viewer draws only rotations: every quaternion unit.
                for t in value["transforms"]:
                    frames[t["child_frame_id"]] = frames.get(t["child_frame_id"], 0) + 1
                    r = t["rotation"]
                    norm = (r["x"] ** 2 + r["y"] ** 2 + r["z"] ** 2 + r["w"] ** 2) ** 0.5
                    if abs(norm - 1.0) > 1e-9:
                        errors.append(f"{t['child_frame_id']}: a quaternion of norm {norm}")
            if errors:
                bad = invalid.setdefault(topic, {"messages": 0, "first": []})
                bad["messages"] += 1
                if len(bad["first"]) < 5:
                    bad["first"].append(f"log time {message.log_time}: {errors[0]}")
            else:
                valid[topic] = valid.get(topic, 0) + 1
print(json.dumps({"counts": counts, "schema_valid": valid, "schema_invalid": invalid, "frames": frames}))
