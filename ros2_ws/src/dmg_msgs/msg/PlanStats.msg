# Statistics of one planning request on a Dexterous Manipulation Graph.

# Nodes in the graph after the request.
uint32 nodes
# Directed edges in the graph after the request.
uint32 edges
# Components in the graph after the request.
uint32 components
# Node expansions performed by this request (0 when the stored graph already held the goal).
uint32 expansions
# Planning time inside the planner, graph growing included [s].
float64 planning_time
# True when a graph stored for this object id was reused.
bool reused
