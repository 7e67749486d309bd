"""The scenario wing: the config schema (`schema`), YAML loading with errors naming the key and the
file (`loading`), and the package data: quadrotor presets (`quadrotors/`) and scenarios (`scenarios/`)."""
