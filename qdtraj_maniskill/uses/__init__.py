"""What a user does with a run's archive: replay it, export it as a dataset, deploy it to a robot
base, inspect a task (the diagnosis and its picture), look at it in the browser (:mod:`.view`),
and the figures these draw."""
