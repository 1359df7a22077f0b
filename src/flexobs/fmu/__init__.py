"""FMU generation: description.toml -> checked spec, C tables, modelDescription.xml, and the
build of the native C FMUs and the pythonfmu flavour."""
