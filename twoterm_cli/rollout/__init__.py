"""The rollout loop (layer 5): the per-episode record, the step loop, counterfactual prefix sharing."""
