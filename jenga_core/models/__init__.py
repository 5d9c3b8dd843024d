"""Physics models of the pushed block: the DynamicsModel protocol, data, and the BNN."""
