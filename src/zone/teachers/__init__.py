"""Teachers: who proposes the tasks (domain randomisation, PAIRED, ...)."""
