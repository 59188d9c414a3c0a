"""Studies and report writers of the optimal stimulation synthesis (results/synthesis/)."""
