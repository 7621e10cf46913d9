"""The `lerobot-train` integration: learning-curve logging and the decoded-frame cache."""
