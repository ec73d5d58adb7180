"""``qdtraj view``: a run's archive in the browser, on viser.

One module per idea, each importable without torch or the simulator (the page must be up in
seconds):

* :mod:`.archive_arrays`: ``archive.pt`` as numpy arrays;
* :mod:`.run_data`: a run folder with its task, summary and replay logs (:func:`~.run_data.load_view_run`);
* :mod:`.meshes`: mesh files and URDF primitives as triangles;
* :mod:`.robot`: the run's robot from ManiSkill's own URDF and meshes, posed along a recorded path;
* :mod:`.scene`: everything the page draws, as plain arrays (:class:`~.scene.ViewScene`);
* :mod:`.families`: the families of successful grasps (also in ``summary.json`` and ``qdtraj run``'s output);
* :mod:`.server`: the viser server, its panel and the playback;
* :mod:`.suite_index`: the page of a suite folder, one entry per task.
"""
