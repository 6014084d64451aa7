#include "twip/params.h"

typedef int twip_params_placeholder_t;
