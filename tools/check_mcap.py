#!/usr/bin/env python3
"""Checks a sonofrag MCAP recording (and optionally its Parquet tables) as an outside user would.

Every channel is decoded through the schema stored in the file: JSON channels are parsed and
validated against their stored jsonschema (required keys, no extra keys, types), protobuf
channels are decoded with mcap-protobuf-support from the stored FileDescriptorSet. Checks that
the counters in /run_end match the messages present, that frame arrays have the declared size,
and that the metadata record `run` and the attachment `scene.toml` are there.

    pip install mcap==1.6.* mcap-protobuf-support pyarrow duckdb
    python tools/check_mcap.py RUN.mcap [--tables DIR] [--partial] [--end-reason REASON]

--partial: the file is the .tmp of a killed run (no summary, maybe a cut record); read the
readable prefix with the streaming reader and check what is there.
--end-reason: the /run_end message must give this reason (e.g. interrupted after a Ctrl-C).
Exit status 0 when every check passes.
"""
import argparse
import json
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message, Schema
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

KIND_OF_TOPIC = {
    "/run_start": "run_start", "/topology": "topology", "/frames": "frame", "/beam_failed": "beam_failed",
    "/energy": "energy_sample", "/target": "target_state", "/run_end": "run_end",
}
JSON_TYPES = {"number": (int, float), "integer": int, "string": str, "object": dict, "array": list, "null": type(None)}


def validate(value, schema, path="$"):
    """A small jsonschema subset: type, properties, required, additionalProperties, items, enum, sizes."""
    types = schema.get("type")
    if types is not None:
        types = types if isinstance(types, list) else [types]
        ok = any(isinstance(value, JSON_TYPES[t]) and not (t in ("number", "integer") and isinstance(value, bool))
                 for t in types)
        if not ok:
            raise ValueError(f"{path}: {value!r} is not of type {types}")
    if "enum" in schema and value not in schema["enum"]:
        raise ValueError(f"{path}: {value!r} not in {schema['enum']}")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for k in schema.get("required", []):
            if k not in value:
                raise ValueError(f"{path}: missing {k}")
        extra = schema.get("additionalProperties", True)
        for k, v in value.items():
            if k in props:
                validate(v, props[k], f"{path}.{k}")
            elif extra is False:
                raise ValueError(f"{path}: unexpected key {k}")
            elif isinstance(extra, dict):
                validate(v, extra, f"{path}.{k}")
    if isinstance(value, list):
        if "minItems" in schema and len(value) < schema["minItems"]:
            raise ValueError(f"{path}: fewer than {schema['minItems']} items")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            raise ValueError(f"{path}: more than {schema['maxItems']} items")
        if "items" in schema:
            for i, v in enumerate(value):
                validate(v, schema["items"], f"{path}[{i}]")


class Decoder:
    def __init__(self):
        self.protobuf = ProtobufDecoderFactory()
        self.cache = {}

    def __call__(self, schema, channel, message):
        key = channel.id
        if key not in self.cache:
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema", f"{channel.topic}: schema encoding {schema.encoding}"
                js = json.loads(schema.data)

                def dec(data, js=js, topic=channel.topic):
                    v = json.loads(data)
                    validate(v, js, topic)
                    return v
                self.cache[key] = dec
            elif channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf"
                self.cache[key] = self.protobuf.decoder_for("protobuf", schema)
            else:
                raise ValueError(f"{channel.topic}: unknown message encoding {channel.message_encoding}")
        return self.cache[key](message.data)


def check_message(kind, v, state):
    if kind == "topology":
        n, m = v.particle_count, v.beam_count
        assert len(v.radius_m) == n and len(v.mass_kg) == n, "topology particle arrays"
        assert len(v.beam_ends) == 2 * m and len(v.rest_length_m) == m and len(v.intact) == m, "topology beam arrays"
        state["particles"] = n
    elif kind == "frame":
        n = v.particle_count
        assert n == state.get("particles", n), f"frame at step {v.step}: {n} particles"
        assert len(v.position_m) == 3 * n and len(v.orientation) == 4 * n, "frame arrays"
        assert len(v.velocity_m_per_s) == 3 * n and len(v.angular_velocity_rad_per_s) == 3 * n, "frame arrays"
        assert v.time_s >= state.get("last_frame_t", -1.0), "frames out of time order"
        state["last_frame_t"] = v.time_s
    elif kind == "run_end":
        state["run_end"] = v


def check_complete(path):
    decode = Decoder()
    counts = Counter()
    state = {}
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        assert summary is not None, "no summary section"
        topics = {c.topic for c in summary.channels.values()}
        assert set(KIND_OF_TOPIC) <= topics, f"missing channels: {set(KIND_OF_TOPIC) - topics}"
        for schema, channel, message in r.iter_messages(log_time_order=False):
            kind = KIND_OF_TOPIC[channel.topic]
            check_message(kind, decode(schema, channel, message), state)
            counts[kind] += 1
        meta = {name: md for name, md in ((m.name, m.metadata) for m in r.iter_metadata())}
        assert "run" in meta, "no metadata record 'run'"
        atts = {a.name: a for a in r.iter_attachments()}
        assert "scene.toml" in atts and atts["scene.toml"].media_type == "application/toml", "no scene attachment"
        n_stat = summary.statistics.message_count
    assert counts["run_start"] == 1 and counts["topology"] == 1 and counts["run_end"] <= 1, dict(counts)
    if counts["run_end"] == 0:
        # A recording that `sonofrag replay --partial` recovered from a killed run: complete as a
        # file, with no /run_end, so there are no published counts to check the messages against.
        assert sum(counts.values()) == n_stat
        print(f"{path}: ok, {sum(counts.values())} messages decoded through their stored schemas: {dict(counts)}; "
              f"no /run_end (a recording recovered from a killed run), so the published counts are not checked")
        return None
    end = state["run_end"]
    for kind, n in end["messages"].items():
        if kind != "run_end":
            assert counts[kind] == n, f"{kind}: {counts[kind]} in the file, {n} published"
    assert sum(counts.values()) == n_stat
    print(f"{path}: ok, {sum(counts.values())} messages decoded through their stored schemas: {dict(counts)}; "
          f"run metadata {sorted(meta['run'])}; scene.toml attached")
    return end


def check_partial(path):
    decode = Decoder()
    counts = Counter()
    schemas, channels, state = {}, {}, {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels[rec.channel_id]
                    kind = KIND_OF_TOPIC[ch.topic]
                    check_message(kind, decode(schemas[ch.schema_id], ch, rec), state)
                    counts[kind] += 1
        except Exception as e:  # the cut record at the end of a killed run
            print(f"{path}: stream stopped at: {type(e).__name__}: {e}")
    assert sum(counts.values()) > 0, "nothing readable"
    print(f"{path}: readable prefix of {sum(counts.values())} messages: {dict(counts)}")


def check_tables(d, end):
    import duckdb
    import pyarrow.parquet as pq
    import glob
    import os
    units = {}
    names = sorted(os.path.basename(p)[:-len(".parquet")] for p in glob.glob(f"{d}/*.parquet"))
    missing = {"frames", "breaks", "energies", "target", "summary"} - set(names)
    assert not missing, f"missing tables: {missing}"
    for t in names:  # every table in the folder, the analysis tables included
        schema = pq.read_schema(f"{d}/{t}.parquet")
        for field in schema:
            md = field.metadata or {}
            assert b"unit" in md, f"{t}.{field.name}: no unit"
            units[f"{t}.{field.name}"] = md[b"unit"].decode()
    assert units["frames.x_m"] == "m" and units["energies.kinetic_translational_j"] == "J"
    con = duckdb.connect()
    q = lambda sql: con.execute(sql).fetchall()
    (frames, particles), = q(f"select count(distinct step), count(distinct particle) from '{d}/frames.parquet'")
    (rows,), = q(f"select count(*) from '{d}/frames.parquet'")
    assert rows == frames * particles
    assert frames == end["messages"]["frame"], (frames, end["messages"])
    (breaks,), = q(f"select count(*) from '{d}/breaks.parquet'")
    assert breaks == end["messages"]["beam_failed"] == end["broken_beams"]
    (energies,), = q(f"select count(*) from '{d}/energies.parquet'")
    assert energies == end["messages"]["energy_sample"]
    (reason, steps), = q(f"select end_reason, steps from '{d}/summary.parquet'")
    assert reason == end["reason"] and steps == end["step"]
    print(f"{d}: ok, duckdb reads {rows} frame rows ({frames} frames x {particles} particles), {breaks} breaks, "
          f"{energies} energy rows; units present on every column of {len(names)} tables")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mcap")
    ap.add_argument("--tables", help="folder of the run's Parquet tables")
    ap.add_argument("--partial", action="store_true", help="the unfinished .tmp of a killed run")
    ap.add_argument("--end-reason", help="the reason /run_end must give")
    a = ap.parse_args()
    if a.partial:
        check_partial(a.mcap)
        return 0
    end = check_complete(a.mcap)
    if end is None:
        if a.end_reason is not None or a.tables:
            print(f"{a.mcap}: --end-reason and --tables need the /run_end this recording lacks", file=sys.stderr)
            return 1
        return 0
    if a.end_reason is not None:
        assert end["reason"] == a.end_reason, f"/run_end reason {end['reason']!r}, expected {a.end_reason!r}"
        print(f"{a.mcap}: /run_end reason {end['reason']} at step {end['step']}")
    if a.tables:
        check_tables(a.tables, end)
    return 0


if __name__ == "__main__":
    sys.exit(main())
