#include "twip/trajectory.h"

typedef int twip_trajectory_placeholder_t;
