from flexobs.cli import run

run()
