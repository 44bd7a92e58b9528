"""What every torc service process shares: the service base class and the bus runtime."""
