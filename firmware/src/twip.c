#include "twip/twip.h"

typedef int twip_top_placeholder_t;
