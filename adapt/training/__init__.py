"""Training machinery: precomputed schedules and the EMA teacher."""
