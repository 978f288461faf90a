"""Data association: which instance of a repeated landmark class each box sees, and the pose that follows."""
