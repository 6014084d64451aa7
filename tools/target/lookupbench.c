/*
 * Host driver of the parameter-name lookup counts (tools/target/lookup_bench.py
 * builds it against a firmware build's libtwip.a and runs it under
 * valgrind --tool=callgrind --collect-atstart=no; docs/target.md).
 *
 * For every entry of the parameter table, and for a few unknown names, it
 * resolves the name once with the linear scan (twip_param_index) and once
 * with the firmware object's sorted index (twip_param_index_fw, the link's
 * lookup), collection toggled on around that call only and the counts dumped
 * as "linear <name>" / "sorted <name>". The name is copied into a 17-byte
 * NUL-terminated buffer first, as link.c's param_name() does with a
 * PARAM_SET's param_id. Exits non-zero if the two lookups disagree or miss.
 */
#include <stdio.h>
#include <string.h>

#include <valgrind/callgrind.h>

#include "twip/twip.h"

static twip_fw_t g_fw; /* static: the object is ~11 KiB */

static int32_t measure(const char *what, const char *id, bool sorted)
{
  char label[64];
  (void)snprintf(label, sizeof label, "%s %s", what, id[0] != '\0' ? id : "(empty)");
  CALLGRIND_ZERO_STATS;
  CALLGRIND_TOGGLE_COLLECT;
  const int32_t r = sorted ? twip_param_index_fw(&g_fw, id) : twip_param_index(id);
  CALLGRIND_TOGGLE_COLLECT;
  CALLGRIND_DUMP_STATS_AT(label);
  return r;
}

static int both(const char *name, int32_t want)
{
  char id[TWIP_PARAM_NAME_MAX + 1];
  memset(id, 0, sizeof id);
  strncpy(id, name, TWIP_PARAM_NAME_MAX);
  const int32_t a = measure("linear", id, false);
  const int32_t b = measure("sorted", id, true);
  if (a != want || b != want) {
    printf("MISMATCH %s: linear %ld sorted %ld want %ld\n", name, (long)a, (long)b, (long)want);
    return 1;
  }
  return 0;
}

int main(void)
{
  twip_cfg_t cfg;
  twip_cfg_defaults(&cfg);
  if (twip_init(&g_fw, &cfg) != TWIP_OK) {
    puts("twip_init failed");
    return 1;
  }
  int rc = 0;
  const uint32_t n = twip_param_count();
  for (uint32_t i = 0; i < n; i++) {
    rc |= both(twip_param_desc(i)->name, (int32_t)i);
  }
  static const char *const unknown[] = {"NO_SUCH_PARAM", "EST_YAW", "EST_YAW1", "AAAA", "ZZZZ", ""};
  for (size_t k = 0; k < sizeof unknown / sizeof unknown[0]; k++) {
    rc |= both(unknown[k], -1);
  }
  printf("lookupbench: %lu names + %lu unknown, %s\n", (unsigned long)n,
         (unsigned long)(sizeof unknown / sizeof unknown[0]), rc == 0 ? "all agree" : "MISMATCH");
  return rc;
}
