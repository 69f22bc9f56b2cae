"""Files: run directories, atomic writes and provenance (`outputs`), and every record read
back checked field by field (`records`)."""
