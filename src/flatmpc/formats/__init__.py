"""Files: scenario files, mission files, geodata and result files."""
