"""The task field table: the loader accepts exactly its keys, and a suite file is named after its file."""

from __future__ import annotations

import yaml

from qdtraj_maniskill.tasks import load_suite, load_task
from qdtraj_maniskill.tasks.schema import SECTIONS, keys


def test_every_field_says_what_it_takes_and_means():
    for section in SECTIONS:
        names = [field.name for field in section.fields]
        assert len(names) == len(set(names)), section.name
        for field in section.fields:
            assert field.value and field.meaning, (section.name, field.name)
            assert field.required == (field.default == ""), (section.name, field.name)


def test_a_key_outside_the_table_is_refused_with_the_tables_keys(tmp_path):
    task = {"joint": "door_hinge", "s_init": "0deg", "s_target": "90deg", "speed": 1}
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump({"object": {"urdf": "builtin:experimental_box"}, "tasks": {"t": task}}))
    task_keys = sorted(keys(next(s for s in SECTIONS if s.name == "task")))
    try:
        load_suite(path)
    except ValueError as error:
        assert f"allowed keys here: {task_keys}" in str(error)
    else:
        raise AssertionError("an unknown key loaded")


def test_a_suite_file_named_differently_from_its_suite_field_loads_under_the_files_name(tmp_path):
    document = {
        "suite": "kitchen",
        "object": {"urdf": "builtin:experimental_box"},
        "tasks": {"door": {"joint": "door_hinge", "s_init": "90deg", "s_target": "0deg"}},
    }
    path = tmp_path / "my_tasks.yaml"
    path.write_text(yaml.safe_dump(document))
    task = load_suite(path)["door"]
    assert (task.suite, task.ref) == ("my_tasks", "my_tasks:door")
    assert load_task(f"{path}:door") == task


def test_the_references_example_suite_uses_only_the_tables_keys():
    from qdtraj_maniskill.tasks.schema import DEFAULTS_FIELDS, EXAMPLE_SUITE, OBJECT_FIELDS, SUITE_FIELDS, TASK_FIELDS

    document = yaml.safe_load(EXAMPLE_SUITE)
    assert set(document) <= set(keys(SUITE_FIELDS))
    assert set(document["object"]) <= set(keys(OBJECT_FIELDS))
    assert set(document["defaults"]) <= set(keys(DEFAULTS_FIELDS))
    for task in document["tasks"].values():
        assert set(keys(TASK_FIELDS)) >= set(task) >= {name for name, required in keys(TASK_FIELDS).items() if required}
