#!/usr/bin/python3
"""Checks an `atc analyze --json` report against docs/analyze-report.schema.json (Debian's
python3-jsonschema, draft 2020-12) and against the rules the schema cannot state.

  check_analyze_report.py validate SCHEMA REPORT [--raw FIELD HEX]...
      the report parses as strict UTF-8 JSON, the schema validates it, its counts agree with its
      runs, and every FIELD (file, or runs.K.status / runs.K.message) holds the raw bytes HEX
      by the documented rule (FIELD_hex if present, else FIELD encoded as UTF-8)
  check_analyze_report.py reject SCHEMA REPORT
      deliberately broken copies of a valid report are each rejected, and the optional fields
      planned for later (controller, theory, robustness) are accepted
Exit 0 when every check holds; otherwise 1 and a line per failure.
"""
import copy
import json
import sys

import jsonschema

failures = []


def fail(msg):
    failures.append(msg)
    print("FAIL: " + msg)


def raw_text(obj, key):
    """The raw bytes of a text field, by the rule of the schema."""
    if key + "_hex" in obj:
        return bytes.fromhex(obj[key + "_hex"])
    return obj[key].encode("utf-8")


def check_text_rule(obj, key, where):
    """FIELD_hex is present exactly when the raw bytes are not UTF-8, and FIELD is then their rendering."""
    raw = raw_text(obj, key)
    try:
        raw.decode("utf-8")
        valid = True
    except UnicodeDecodeError:
        valid = False
    if valid and key + "_hex" in obj:
        fail(f"{where}.{key}_hex present, but the raw bytes are valid UTF-8")
    if not valid and obj[key] != raw.decode("utf-8", "backslashreplace"):
        fail(f"{where}.{key} = {obj[key]!r} is not the \\xHH rendering of {raw!r}")


def load(path):
    with open(path, encoding="utf-8", errors="strict") as f:  # raises on invalid UTF-8
        return json.load(f)


def validate(schema, report, raws):
    errors = sorted(jsonschema.Draft202012Validator(schema).iter_errors(report), key=lambda e: list(e.path))
    for e in errors:
        fail("schema: at /" + "/".join(str(p) for p in e.path) + ": " + e.message[:300])
    if errors:
        return
    runs = report["runs"]
    if report["runs_analysed"] != len(runs):
        fail("runs_analysed != len(runs)")
    failing = [r["run"] for r in runs if r["verdict"] == "fail"]
    not_judged = [r["run"] for r in runs if r["verdict"] == "not_judged"]
    if report["failing_runs"] != failing:
        fail(f"failing_runs {report['failing_runs']} != runs whose verdict is fail {failing}")
    if report["not_judged_runs"] != not_judged:
        fail(f"not_judged_runs {report['not_judged_runs']} != runs whose verdict is not_judged {not_judged}")
    if (report["runs_passed"], report["runs_not_judged"], report["runs_failed"]) != \
            (len(runs) - len(failing) - len(not_judged), len(not_judged), len(failing)):
        fail("runs_passed, runs_not_judged, runs_failed disagree with the runs' verdicts")
    counts, exceeded = {}, {}
    for r in runs:
        # The verdict by the rule of verification.h, from the checks alone.
        statuses = [c["status"] for c in r["checks"].values()]
        rule = ("fail" if "fail" in statuses else
                "not_judged" if r.get("theory") == "outside" or "not_judged" in statuses else "pass")
        if r["verdict"] != rule:
            fail(f"run {r['run']}: verdict {r['verdict']} but its checks say {rule}")
        if r["pass"] != (r["verdict"] == "pass"):
            fail(f"run {r['run']}: pass disagrees with its verdict")
        if r["verdict"] == "pass" and any(c["judged"] == 0 for c in r["checks"].values()):
            fail(f"run {r['run']}: a pass with a check that judged nothing")
        if ("verdict_reason" in r) != (r["verdict"] == "not_judged"):
            fail(f"run {r['run']}: verdict_reason present exactly when not judged")
        for name, c in r["checks"].items():
            want = ("pass" if c["judged"] > 0 else "not_judged") if c["pass"] else \
                   ("exceeded" if c.get("reported_only") else "fail")
            if c["status"] != want:
                fail(f"run {r['run']}: {name} status {c['status']}, expected {want}")
            if c["status"] == "fail":
                counts[name] = counts.get(name, 0) + 1
            if c["status"] == "exceeded":
                exceeded[name] = exceeded.get(name, 0) + 1
    if counts != report["check_failures"]:
        fail(f"check_failures {report['check_failures']} != failed checks of the runs {counts}")
    if exceeded != report["checks_exceeded"]:
        fail(f"checks_exceeded {report['checks_exceeded']} != exceeded checks of the runs {exceeded}")
    check_text_rule(report, "file", "")
    for k, r in enumerate(runs):
        for key in ("status", "message"):
            check_text_rule(r, key, f"runs.{k}")
    for field, hexbytes in raws:
        parts = field.split(".")
        obj = report
        for p in parts[:-1]:
            obj = obj[int(p)] if isinstance(obj, list) else obj[p]
        got = raw_text(obj, parts[-1])
        if got != bytes.fromhex(hexbytes):
            fail(f"{field}: raw bytes {got!r} != expected {bytes.fromhex(hexbytes)!r}")


def reject(schema, report):
    v = jsonschema.Draft202012Validator(schema)
    if not v.is_valid(report):
        fail("the report to break is not valid to begin with")
        return

    def broken(what, edit):
        r = copy.deepcopy(report)
        edit(r)
        if v.is_valid(r):
            fail("accepted a report with " + what)

    broken("no runs_passed", lambda r: r.pop("runs_passed"))
    broken("a string where a number must be (final_e_x = 'inf')",
           lambda r: r["runs"][0]["stats"].__setitem__("final_e_x", "inf"))
    broken("a number where a string must be (status)", lambda r: r["runs"][0].__setitem__("status", 0))
    broken("null for an integer (samples)", lambda r: r.__setitem__("samples", None))
    broken("a negative count", lambda r: r["runs"][0]["checks"]["rate"].__setitem__("violations", -1))
    broken("a check without t_worst", lambda r: r["runs"][0]["checks"]["rate"].pop("t_worst"))
    broken("a run without the identity check", lambda r: r["runs"][0]["checks"].pop("identity"))
    broken("an unknown field in a check", lambda r: r["runs"][0]["checks"]["rate"].__setitem__("wurst", 1.0))
    broken("an unknown top-level field", lambda r: r.__setitem__("extra", 1))
    broken("another report schema", lambda r: r.__setitem__("report_schema", "atc.analyze-report/3"))
    broken("version 1's name on a version 2 report", lambda r: r.__setitem__("report_schema", "atc.analyze-report/1"))
    broken("no verdict", lambda r: r["runs"][0].pop("verdict"))
    broken("verdict = 'ok'", lambda r: r["runs"][0].__setitem__("verdict", "ok"))
    broken("a check without judged", lambda r: r["runs"][0]["checks"]["rate"].pop("judged"))
    broken("a check status 'reported'", lambda r: r["runs"][0]["checks"]["rate"].__setitem__("status", "reported"))
    broken("no runs_not_judged", lambda r: r.pop("runs_not_judged"))
    broken("no checks_exceeded", lambda r: r.pop("checks_exceeded"))
    broken("file_hex that is not hex", lambda r: r.__setitem__("file_hex", "zz"))
    broken("theory = 'maybe'", lambda r: r["runs"][0].__setitem__("theory", "maybe"))
    broken("a robustness figure that is text", lambda r: r["runs"][0].__setitem__("robustness", {"margin": "big"}))
    broken("a quantile without p95", lambda r: r["quantiles"]["final_e_x"].pop("p95"))

    future = copy.deepcopy(report)
    future["controller"] = "yih_wu_2020"
    for r in future["runs"]:
        r["controller"] = "yih_wu_2020"
        r["theory"] = "outside"
        r["robustness"] = {"gain_margin": 2.5, "delay_margin_s": None}
    future["runs"][0]["theory"] = None
    for e in v.iter_errors(future):
        fail("rejected the planned optional fields: " + e.message[:300])


def main():
    if len(sys.argv) < 4 or sys.argv[1] not in ("validate", "reject"):
        sys.exit(__doc__)
    schema = load(sys.argv[2])
    jsonschema.Draft202012Validator.check_schema(schema)
    try:
        report = load(sys.argv[3])
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        print(f"FAIL: {sys.argv[3]} is not UTF-8 JSON: {e}")
        sys.exit(1)
    if sys.argv[1] == "validate":
        rest = sys.argv[4:]
        if len(rest) % 3 or any(rest[i] != "--raw" for i in range(0, len(rest), 3)):
            sys.exit(__doc__)
        validate(schema, report, [(rest[i + 1], rest[i + 2]) for i in range(0, len(rest), 3)])
    else:
        reject(schema, report)
    print("ok" if not failures else f"{len(failures)} failures")
    sys.exit(1 if failures else 0)


main()
