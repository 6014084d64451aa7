#include "twip/estimator.h"

typedef int twip_estimator_placeholder_t;
