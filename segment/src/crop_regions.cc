// 8-connected run labelling of the crop steps' masks (crop.h).
#include "crop_regions.h"

#include <algorithm>

namespace phenopod::crop {

namespace {

int32_t Root(int32_t* parent, int32_t a) {
  while (parent[a] != a) a = parent[a] = parent[parent[a]];
  return a;
}

}  // namespace

void LabelRuns8(const uint8_t* __restrict mask, int w, int h, Runs* runs) {
  runs->begin.clear();
  runs->end.clear();
  thread_local std::vector<int32_t> parent_buf;
  // Runs of each row, then the union with the previous row's runs that touch it (8-connected:
  // a run [b, e) touches the runs of the row above that overlap [b - 1, e + 1)).
  size_t prev_first = 0, prev_last = 0;
  for (int v = 0; v < h; ++v) {
    const size_t row = static_cast<size_t>(v) * w;
    const size_t first = runs->begin.size();
    for (int u = 0; u < w;) {
      while (u < w && !mask[row + u]) ++u;
      if (u == w) break;
      const int b = u;
      while (u < w && mask[row + u]) ++u;
      runs->begin.push_back(static_cast<int32_t>(row + b));
      runs->end.push_back(static_cast<int32_t>(row + u));
    }
    const size_t last = runs->begin.size();
    parent_buf.resize(last);
    int32_t* parent = parent_buf.data();
    const int32_t* begin = runs->begin.data();
    const int32_t* end = runs->end.data();
    // Offsets of the previous row's runs, brought to this row.
    size_t j = prev_first;
    for (size_t k = first; k < last; ++k) {
      const int32_t b = begin[k] - w, e = end[k] - w;  // this run, moved up a row
      parent[k] = static_cast<int32_t>(k);
      while (j < prev_last && end[j] < b) ++j;  // ends left of b - 1
      for (size_t jj = j; jj < prev_last && begin[jj] <= e; ++jj) {
        const int32_t a = Root(parent, static_cast<int32_t>(jj)), c = Root(parent, static_cast<int32_t>(k));
        if (a < c) parent[c] = a;
        else parent[a] = c;
      }
    }
    prev_first = first;
    prev_last = last;
  }
  // Components numbered by their first run (the smallest run index of a set is its root).
  const size_t n = runs->begin.size();
  runs->label.resize(n);
  int32_t* parent = parent_buf.data();
  int32_t* label = runs->label.data();
  int count = 1;
  for (size_t k = 0; k < n; ++k) {
    const int32_t r = Root(parent, static_cast<int32_t>(k));
    label[k] = r == static_cast<int32_t>(k) ? count++ : label[r];
  }
  runs->count = count;
}

}  // namespace phenopod::crop
