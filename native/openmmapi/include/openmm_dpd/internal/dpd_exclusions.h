#ifndef OPENMM_DPD_EXCLUSIONS_H_
#define OPENMM_DPD_EXCLUSIONS_H_

/* The pairs without a conservative term (DPDPairForce::setExclusions: out of a fused force's
   forces and of either path's conservative virial), as one table by particle for the host
   kernels and the device's upload (the CPU kernel's relabelled by pair key): particle i's
   partners are partner[start[i]] .. partner[start[i + 1] - 1], both ways.  Built once per
   change of the force; a lookup scans a bead's few partners (bonded neighbours). */

#include <vector>

namespace OpenMMDPD {

struct DPDExclusionTable {
    std::vector<int> start, partner;

    /* The table of the flat pairs p1, p2, ... over `size` labels; `label` (if not empty) maps a
       particle to its label (the CPU kernel's beads are numbered by their pair key). */
    static DPDExclusionTable of(const std::vector<int>& pairs, int size, const std::vector<int>& label = {}) {
        DPDExclusionTable table;
        table.start.assign(size + 1, 0);
        auto labelOf = [&](int p) { return label.empty() ? p : label[p]; };
        for (size_t k = 0; k < pairs.size(); k++)
            table.start[labelOf(pairs[k]) + 1]++;
        for (int i = 0; i < size; i++)
            table.start[i + 1] += table.start[i];
        table.partner.resize(pairs.size());
        std::vector<int> fill(table.start.begin(), table.start.end() - 1);
        for (size_t k = 0; k < pairs.size(); k += 2) {
            int i = labelOf(pairs[k]), j = labelOf(pairs[k + 1]);
            table.partner[fill[i]++] = j;
            table.partner[fill[j]++] = i;
        }
        return table;
    }
    bool empty() const { return partner.empty(); }
    bool excludes(int i, int j) const {
        for (int k = start[i]; k < start[i + 1]; k++)
            if (partner[k] == j)
                return true;
        return false;
    }
};

} // namespace OpenMMDPD

#endif
