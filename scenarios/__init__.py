"""The scenario files of the paper's figures (TOML), shipped as package data."""
