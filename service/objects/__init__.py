"""Objects: stored captures (normalised image stacks) with relit tiles and pixels."""
