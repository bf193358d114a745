"""The laboratory: the bus-free encounter runner with its synthetic sonar, the campaign, the benches,
the optimum they are judged against and their figures. Nothing on the vehicle imports it."""
