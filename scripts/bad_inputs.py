#!/usr/bin/env python3
"""Runs planguard on bad input as a new user would and prints the table of docs/reliability.md.

Usage: python3 scripts/bad_inputs.py [PLANGUARD] > table.md

Each case prepares files in a scratch folder, runs one command, and records its exit code and
the first line of what it printed on stderr (the scratch folder shown as `$T`). A case also names
the test that checks the same behaviour; the script fails if that test name is not in the code,
or if a case that must fail exits 0. About 2 minutes (it learns one tiny plan).
"""

import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
PG = sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "target/release/planguard")
T = pathlib.Path(tempfile.mkdtemp(prefix="pg-bad-"))
SER = (ROOT / "assets/scenarios/ser.toml").read_text()
TASK = (ROOT / "assets/tasks/pick_place.toml").read_text()
URDF = (ROOT / "assets/robots/fetch.urdf").read_text()


def sh(args, check=False):
    r = subprocess.run([PG] + args, cwd=ROOT, capture_output=True, text=True)
    if check and r.returncode != 0:
        sys.exit(f"setup failed: {args}: {r.stderr}")
    return r


def write(name, text):
    p = T / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return str(p)


def flip(path, at=None):
    b = bytearray(pathlib.Path(path).read_bytes())
    b[len(b) // 2 if at is None else at] ^= 0x04
    pathlib.Path(path).write_bytes(bytes(b))


# Shared fixtures: a tiny D_M, demos and plan.
sh(["collect", "--episodes", "6", "--seed", "1", "--out", str(T / "dm")], check=True)
sh(["demo", "--count", "3", "--seed", "2", "--out", str(T / "demos")], check=True)
TINY = ["--epochs", "1", "--hidden", "8", "--iterations", "4", "--d-model", "8", "--heads", "2",
        "--layers", "1", "--ff", "16", "--window", "10", "--fine-tune-steps", "2", "--no-monitors"]
sh(["learn", "--random", str(T / "dm"), "--demos", str(T / "demos"), "--out", str(T / "plan")]
   + TINY, check=True)

CASES = []


def case(area, what, args, test, prepare=None, must_fail=True, stream="stderr"):
    CASES.append((area, what, args, test, prepare, must_fail, stream))


# Scenarios, tasks, robots.
case("scenario", "missing file", ["sim", "run", "--scenario", "nope.toml"],
     "a_missing_file_is_named_in_the_error")
case("scenario", "malformed TOML", ["sim", "run", "--scenario", "$T/broken.toml"],
     "malformed_toml_names_the_file", lambda: write("broken.toml", "name = "))
case("scenario", "misspelt key in `[[tables]]` (`heigth`)",
     ["sim", "run", "--scenario", "$T/typo.toml"], "a_misspelt_key_inside_a_section_is_an_error_naming_it",
     lambda: write("typo.toml", SER.replace("height = 0.72", "heigth = 0.72", 1)))
case("scenario", "misspelt key in `[physics]` (`grip_forse`)",
     ["sim", "run", "--scenario", "$T/typo2.toml"], "a_misspelt_key_inside_a_section_is_an_error_naming_it",
     lambda: write("typo2.toml", SER.replace("grip_force_gain =", "grip_forse_gain =", 1)))
case("scenario", "empty uniform range", ["sim", "run", "--scenario", "$T/range.toml"],
     "empty_uniform_range_is_rejected",
     lambda: write("range.toml", SER.replace("[0.15, 0.9]", "[0.9, 0.15]", 1)))
case("scenario", "door in no wall", ["sim", "run", "--scenario", "$T/door.toml"],
     "empty_uniform_range_is_rejected",
     lambda: write("door.toml", SER.replace('door_wall = "x_min"', 'door_wall = "ceiling"', 1)))
case("scenario", "a table inside a wall", ["sim", "run", "--scenario", "$T/wall.toml"],
     "tables_in_a_wall_or_on_each_other_and_cubes_off_their_table_are_refused",
     lambda: write("wall.toml", SER.replace('name = "TableB"\nx = 6.3', 'name = "TableB"\nx = 4.1', 1)))
case("scenario", "two tables on each other", ["sim", "run", "--scenario", "$T/stack.toml"],
     "tables_in_a_wall_or_on_each_other_and_cubes_off_their_table_are_refused",
     lambda: write("stack.toml", SER.replace('name = "TableA"\nx = 2.0', 'name = "TableA"\nx = 6.0', 1)))
case("scenario", "a cube off its table", ["sim", "run", "--scenario", "$T/cube.toml"],
     "tables_in_a_wall_or_on_each_other_and_cubes_off_their_table_are_refused",
     lambda: write("cube.toml", SER.replace("dx = -0.12", "dx = 1.5", 1)))
case("task", "unknown object", ["sim", "run", "--task", "$T/obj.toml"],
     "unknown_object_is_an_error_naming_file_and_object",
     lambda: write("obj.toml", TASK.replace('"cube1"', '"cube9"', 1)))
case("task", "an action name given twice", ["sim", "run", "--task", "$T/twice.toml"],
     "a_name_given_twice_is_an_error_and_unnamed_actions_of_a_kind_are_not",
     lambda: write("twice.toml", TASK + '\n[[actions]]\nkind = "move"\ntarget = "TableA"\nname = "pick"\n'))
case("task", "a pick of a table", ["sim", "run", "--task", "$T/pick.toml"],
     "unknown_object_is_an_error_naming_file_and_object",
     lambda: write("pick.toml", TASK.replace('"cube1"', '"TableB"', 1)))
case("task", "unknown action kind", ["sim", "run", "--task", "$T/kind.toml"],
     "unknown_action_kind_and_empty_task_are_errors",
     lambda: write("kind.toml", TASK.replace('kind = "place"', 'kind = "throw"', 1)))
case("robot", "no `base_link` (another robot)", ["robot", "check", "$T/other.urdf"],
     "urdf_without_gripper_link_is_an_error",
     lambda: write("other.urdf", '<robot name="x"><link name="panda_link0"/></robot>'))
case("robot", "a NaN joint limit", ["robot", "check", "$T/nan.urdf"],
     "regression_a_nan_or_inverted_joint_limit_panicked_the_inverse_kinematics",
     lambda: write("nan.urdf", URDF.replace('lower="-1.221"', 'lower="NaN"', 1)))
case("robot", "an inverted joint limit", ["robot", "check", "$T/inv.urdf"],
     "regression_a_nan_or_inverted_joint_limit_panicked_the_inverse_kinematics",
     lambda: write("inv.urdf", URDF.replace('lower="-1.221"', 'lower="1.6"', 1)))
case("robot", "a zero joint axis", ["robot", "check", "$T/axis.urdf"],
     "regression_a_nan_or_inverted_joint_limit_panicked_the_inverse_kinematics",
     lambda: write("axis.urdf", URDF.replace('<axis xyz="0 1 0"/><limit lower="-1.221"',
                                             '<axis xyz="0 0 0"/><limit lower="-1.221"', 1)))
case("robot", "a joint cycle", ["robot", "check", "$T/cycle.urdf"],
     "a_joint_cycle_or_a_link_with_two_parents_is_refused",
     lambda: write("cycle.urdf", URDF.replace("</robot>", '<link name="a"/><link name="b"/>'
                                              '<joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>'
                                              '<joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint></robot>', 1)))
case("robot", "a link with two parents", ["robot", "check", "$T/two.urdf"],
     "a_joint_cycle_or_a_link_with_two_parents_is_refused",
     lambda: write("two.urdf", URDF.replace("</robot>", '<joint name="again" type="fixed"><parent link="base_link"/>'
                                            '<child link="gripper_link"/></joint></robot>', 1)))
case("robot", "malformed XML", ["robot", "check", "$T/xml.urdf"],
     "robot_without_finger_joints_is_rejected_with_the_file_name",
     lambda: write("xml.urdf", URDF[: len(URDF) // 2]))

PANDA_PATH = "assets/robots/third_party/franka_panda/panda.urdf"
PANDA = (ROOT / PANDA_PATH).read_text()
case("robot", "another robot (a Panda) without `--tip`", ["robot", "check", PANDA_PATH],
     "bad_requests_are_errors_naming_what_to_give")
case("robot", "an unknown `--tip` link", ["robot", "check", PANDA_PATH, "--tip", "hand"],
     "bad_requests_are_errors_naming_what_to_give")
case("robot", "a tip not below the base",
     ["robot", "check", PANDA_PATH, "--base", "panda_hand", "--tip", "panda_link2"],
     "bad_requests_are_errors_naming_what_to_give")
case("robot", "2 joint values for a 7-joint chain",
     ["robot", "check", PANDA_PATH, "--tip", "panda_hand", "--joints", "0,0"],
     "bad_requests_are_errors_naming_what_to_give")
case("robot", "a mimic of a missing joint", ["robot", "check", "$T/mimic.urdf", "--tip", "panda_rightfinger"],
     "bad_trees_axes_limits_and_mimics_are_refused",
     lambda: write("mimic.urdf", PANDA.replace('<mimic joint="panda_finger_joint1"/>', '<mimic joint="ghost"/>', 1)))
case("robot", "two root links", ["robot", "check", "$T/roots.urdf", "--tip", "panda_hand"],
     "bad_trees_axes_limits_and_mimics_are_refused",
     lambda: write("roots.urdf", PANDA.replace("</robot>", '<link name="stray"/></robot>', 1)))

# Collecting and datasets.
case("collect", "`--episodes 0`", ["collect", "--episodes", "0", "--out", "$T/c0"],
     "bad_options_are_clear_errors")
case("collect", "into a folder that is not a dataset", ["collect", "--episodes", "1", "--out", "$T/notes"],
     "mismatched_out_is_refused_and_left_untouched", lambda: write("notes/todo.txt", "mine"))
case("collect", "into a dataset of other settings", ["collect", "--episodes", "1", "--object-perception",
                                                      "--out", "$T/dm"], "mismatched_out_is_refused_and_left_untouched")
case("collect", "a second writer of one folder", ["collect", "--episodes", "1", "--out", "$T/held"],
     "regression_two_writers_of_one_folder_mixed_their_episodes",
     lambda: (shutil.copytree(T / "dm", T / "held"),
              (T / "held/.planguard.lock").write_text(json.dumps(
                  {"pid": 1, "command": "planguard collect --out held", "started": int(time.time()) - 60, "token": "x"}))))
case("demo", "grip force above the fingers' 60 N", ["demo", "--count", "1", "--grip-force", "50,70", "--out", "$T/d1"],
     "firm_grip_demos_record_their_range_and_refuse_bad_or_mixed_ranges")
case("demo", "`--grip-force` not two numbers", ["demo", "--grip-force", "30", "--out", "$T/d2"],
     "firm_grip_demos_record_their_range_and_refuse_bad_or_mixed_ranges")
case("demo", "`--drop-failed-attempts` without redos", ["demo", "--drop-failed-attempts", "--out", "$T/d3"],
     "failed_demo_attempts_are_kept_before_the_redo_and_labelled_failure")
case("data", "a truncated data file", ["data", "validate", "$T/trunc"], "truncated_parquet_names_the_file",
     lambda: (shutil.copytree(T / "dm", T / "trunc"),
              (T / "trunc/data/chunk-000/episode_000001.parquet").write_bytes(
                  (T / "dm/data/chunk-000/episode_000001.parquet").read_bytes()[:500])))
case("data", "a flipped byte in a data file", ["data", "validate", "$T/flip"],
     "regression_flipped_bytes_in_a_data_file_went_undetected",
     lambda: (shutil.copytree(T / "dm", T / "flip"), flip(T / "flip/data/chunk-000/episode_000002.parquet")))
case("data", "no `meta/info.json`", ["data", "validate", "$T/noinfo"], "missing_info_json_says_so",
     lambda: (shutil.copytree(T / "dm", T / "noinfo"), os.remove(T / "noinfo/meta/info.json")))
case("data", "a data file not listed in the metadata", ["data", "validate", "$T/unlisted"],
     "unlisted_data_file_and_wrong_totals_are_reported",
     lambda: (shutil.copytree(T / "dm", T / "unlisted"),
              shutil.copy(T / "dm/data/chunk-000/episode_000001.parquet",
                          T / "unlisted/data/chunk-000/episode_000099.parquet")))
case("data", "a stray file in `data/` (a warning, exit 0)", ["data", "validate", "$T/stray"],
     "stray_and_stale_temp_files_are_warned_about",
     lambda: (shutil.copytree(T / "dm", T / "stray"), write("stray/data/chunk-000/stray.parquet", "x")),
     must_fail=False, stream="stdout")
case("data", "garbage `meta/episodes.parquet`", ["data", "info", "$T/garbage"],
     "garbage_episode_table_is_refused_on_open",
     lambda: (shutil.copytree(T / "dm", T / "garbage"), write("garbage/meta/episodes.parquet", "PAR1 no")))
case("data", "`merge A A`", ["data", "merge", "$T/dm", "$T/dm", "--out", "$T/m1"],
     "merging_a_dataset_with_itself_is_refused")
case("data", "`merge` into an existing folder", ["data", "merge", "$T/dm", "--out", "$T/demos"],
     "merge_refuses_incompatible_inputs_and_writes_nothing")
case("data", "`merge` of incompatible datasets", ["data", "merge", "$T/dm", "$T/op", "--out", "$T/m2"],
     "merge_refuses_incompatible_inputs_and_writes_nothing",
     lambda: sh(["collect", "--episodes", "1", "--object-perception", "--out", str(T / "op")], check=True))
case("data", "CSV import: a missing column", ["data", "import", "--csv", "$T/a.csv", "--features", "x,z",
                                              "--out", "$T/i1"], "bad_csv_files_give_errors_naming_file_and_line",
     lambda: write("a.csv", "x,y\n1,2\n3,4\n"))
case("data", "CSV import: a non-number", ["data", "import", "--csv", "$T/b.csv", "--features", "x,y",
                                          "--out", "$T/i2"], "bad_csv_files_give_errors_naming_file_and_line",
     lambda: write("b.csv", "x,y\n1,2\n3,abc\n"))
case("data", "CSV import: a header and no rows", ["data", "import", "--csv", "$T/c.csv", "--features", "x,y",
                                                  "--out", "$T/i3"], "bad_csv_files_give_errors_naming_file_and_line",
     lambda: write("c.csv", "x,y\n"))
case("data", "export of an episode that does not exist", ["data", "export", "$T/dm", "--episode", "99",
                                                          "--out", "$T/e.csv"],
     "unknown_episode_and_unknown_input_name_the_path")
for flag, fmt in [("--out", "CSV"), ("--mcap", "MCAP"), ("--lerobot", "LeRobot")]:
    case("data", f"{fmt} export into a folder that cannot be written",
         ["data", "export", "$T/dm", flag, "/proc/planguard-cannot-write/out"],
         "unwritable_outputs_are_clear_errors")

# Learning.
case("learn", "demos passed as `--random`", ["learn", "--random", "$T/demos", "--demos", "$T/demos",
                                             "--out", "$T/p1"], "tiny_pipeline_writes_a_plan_and_resumes_from_the_cache")
case("learn", "random executions passed as `--demos`", ["learn", "--random", "$T/dm", "--demos", "$T/dm",
                                                        "--out", "$T/p3"],
     "tiny_pipeline_writes_a_plan_and_resumes_from_the_cache")
case("collect", "an output folder that cannot be written", ["collect", "--episodes", "1", "--out",
                                                          "/proc/planguard-cannot-write/out"],
     "unwritable_outputs_are_clear_errors")
case("learn", "a missing dataset", ["learn", "--random", "$T/none", "--demos", "$T/demos", "--out", "$T/p2"],
     "missing_and_mismatched_inputs_are_clear_errors")
case("learn", "`--out` a folder that is not a plan", ["learn", "--random", "$T/dm", "--demos", "$T/demos",
                                                      "--out", "$T/notes"], "missing_and_mismatched_inputs_are_clear_errors")
case("learn", "`--val-fraction 1.5`", ["train", "action-model", "--data", "$T/dm", "--out", "$T/am",
                                        "--val-fraction", "1.5"], "a_validation_share_outside_0_1_is_refused_before_any_work")
case("learn", "another D_M at the same path (exit 0: relearned, and says why)",
     ["learn", "--random", "$T/dm", "--demos", "$T/demos", "--out", "$T/plan"] + TINY,
     "tiny_pipeline_writes_a_plan_and_resumes_from_the_cache",
     lambda: (shutil.rmtree(T / "dm2", ignore_errors=True),
              sh(["collect", "--episodes", "6", "--seed", "9", "--out", str(T / "dm2")], check=True),
              shutil.rmtree(T / "dm"), shutil.move(str(T / "dm2"), str(T / "dm"))),
     must_fail=False)
case("learn", "a second learning run on one cache", ["learn", "--random", "$T/dm", "--demos", "$T/demos",
                                                     "--out", "$T/plan"] + TINY,
     "a_second_writer_is_refused_naming_the_holder_and_the_lock_goes_with_the_first",
     lambda: (T / "plan.cache/.planguard.lock").write_text(json.dumps(
         {"pid": 1, "command": "planguard learn --out plan", "started": int(time.time()) - 60, "token": "x"})))
case("controllers", "`--demos-used 0`", ["controllers", "fit", "--demos", "$T/demos", "--demos-used", "0",
                                         "--out", "$T/c.json"], "bad_inputs_give_clear_errors")
case("controllers", "more demos than the dataset has", ["controllers", "fit", "--demos", "$T/demos",
                                                        "--demos-used", "100", "--out", "$T/c.json"],
     "bad_inputs_give_clear_errors")

# Plans and execution.
case("plan", "a missing bundle", ["run", "--plan", "$T/none"], "tampered_partial_and_mismatched_bundles_are_clear_errors")
case("plan", "plan.json edited by hand", ["plan", "show", "$T/edited"],
     "regression_an_edited_threshold_in_plan_json_was_shown_but_not_used",
     lambda: (shutil.copytree(T / "plan", T / "edited"),
              write("edited/plan.json", (T / "plan/plan.json").read_text().replace('"pick": 0.5', '"pick": 0.9', 1))))
case("plan", "a flipped byte in a detector's weights", ["plan", "show", "$T/flipped"],
     "tampered_partial_and_mismatched_bundles_are_clear_errors",
     lambda: (shutil.copytree(T / "plan", T / "flipped"),
              flip(T / "flipped/detectors/pick/weights.safetensors")))
case("plan", "a threshold outside [0, 1]", ["plan", "thresholds", "$T/plan", "pick=1.5"],
     "regression_an_edited_threshold_in_plan_json_was_shown_but_not_used")
case("plan", "a threshold for a kind that does not exist", ["plan", "thresholds", "$T/plan", "pik=0.3"],
     "regression_an_edited_threshold_in_plan_json_was_shown_but_not_used")
case("plan", "`compose` for a task with an unknown kind", ["plan", "compose", "--plan", "$T/plan", "--task",
                                                          "$T/kind.toml", "--out", "$T/p8"],
     "unknown_action_kind_and_empty_task_are_errors")
case("run", "`--online-kinds` without online monitoring", ["run", "--plan", "$T/plan", "--online-kinds", "pick"],
     "bad_options_are_clear_errors")
case("run", "`--recover` with a bad policy", ["run", "--plan", "$T/plan", "--recover", "retry:x"],
     "bad_options_are_clear_errors")
case("run", "`--runs 0`", ["run", "--plan", "$T/plan", "--runs", "0"], "bad_options_are_clear_errors")

# DMPs.
case("dmp", "a rollout of 10^12 samples", ["dmp", "rollout", "--dmp", "$T/m.json", "--dt", "1e-9",
                                           "--duration", "1000", "--out", "$T/r.csv"],
     "regression_a_rollout_of_billions_of_samples_aborted_on_the_allocation",
     lambda: (write("t.csv", "t,x\n0,0\n0.5,0.4\n1,1\n"),
              sh(["dmp", "fit", "--demo", str(T / "t.csv"), "--out", str(T / "m.json")], check=True)))
case("dmp", "a corrupt model file", ["dmp", "rollout", "--dmp", "$T/bad.json", "--out", "$T/r.csv"],
     "model_file_roundtrip_is_bit_exact_and_bad_files_are_rejected", lambda: write("bad.json", '{"format": "x"'))
case("dmp", "a trajectory CSV with a NaN", ["dmp", "fit", "--demo", "$T/nan.csv", "--out", "$T/m2.json"],
     "fit_rejects_bad_demos_clearly", lambda: write("nan.csv", "t,x\n0,0\n0.5,NaN\n1,1\n"))

# Reproduction and reports.
case("reproduce", "`--out` naming a file", ["reproduce", "--out", "$T/t.csv"], "out_that_is_a_file_is_refused")
case("reproduce", "`--alpha 1.5`", ["reproduce", "--out", "$T/r", "--alpha", "1.5"],
     "bad_settings_and_bad_results_files_are_errors")
case("reproduce", "a second reproduction into one folder", ["reproduce", "--out", "$T/busy", "--quick"],
     "a_second_writer_is_refused_naming_the_holder_and_the_lock_goes_with_the_first",
     lambda: write("busy/.planguard.lock", json.dumps(
         {"pid": 1, "command": "planguard reproduce --out busy", "started": int(time.time()) - 60, "token": "x"})))
case("report", "a corrupt results.json", ["report", "--results", "$T/results.json", "--out", "$T/rep"],
     "results_json_round_trips_and_bad_files_are_named", lambda: write("results.json", '{"format_version": 1,'))


def known_tests():
    names = set()
    for p in ROOT.glob("crates/**/*.rs"):
        names.update(re.findall(r"fn ([a-z0-9_]+)\s*\(", p.read_text()))
    return names


def main():
    tests = known_tests()
    rows = []
    for area, what, args, test, prepare, must_fail, stream in CASES:
        if test not in tests:
            sys.exit(f"case {what!r}: no test named {test}")
        if prepare:
            prepare()
        r = sh([a.replace("$T", str(T)) for a in args])
        out = r.stderr if stream == "stderr" else r.stdout
        lines = [l for l in out.splitlines() if l.strip()]
        if stream == "stdout":
            lines = [l for l in lines if "warning" in l] or lines
        elif args[:2] == ["data", "validate"]:
            # The problems are listed on stdout; stderr says only how many.
            lines = [l for l in r.stdout.splitlines() if l.startswith("problem")] or lines
        else:
            lines = [l for l in lines if l.startswith("error")] or lines
        msg = (lines[0] if lines else "").replace(str(T), "$T").replace("|", "\\|")
        if must_fail and r.returncode == 0:
            sys.exit(f"case {what!r} exited 0: {msg}")
        cmd = "planguard " + " ".join(args).replace("|", "\\|")
        rows.append(f"| {area} | {what} | `{cmd}` | {r.returncode} | {msg} | `{test}` |")
    print("| area | input | command | exit | what the user reads (first line) | test |")
    print("|---|---|---|---|---|---|")
    print("\n".join(rows))
    print(f"\n{len(rows)} cases.")
    shutil.rmtree(T, ignore_errors=True)


main()
