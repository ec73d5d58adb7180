"""The run folder: its file names and reader (layout), its settings (config), the single-writer
lock, the task fingerprint a folder is checked against, and the replay log."""
