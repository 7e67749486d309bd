"""climb-formation: a PettingZoo environment of camera quadrotors filming a climber."""
