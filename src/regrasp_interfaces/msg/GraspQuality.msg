# Evaluator's grasp quality (may use the simulator's hand-object contact points).
bool force_closure
# Ferrari-Canny epsilon of the grasp wrench space (torques scaled by 1/object radius).
float64 epsilon
# Epsilon of the object's grasp spec executed at the true pose (reference value).
float64 epsilon_nominal
uint32 num_contacts
float64 friction_coefficient
# "L1" or "Linf".
string metric
