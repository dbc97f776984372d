"""State, contexts and queries: the API both backends share."""
