// One selection for the whole console: the table, the form, the plots and the 3D view's camera.
// `ids` are the drones a command goes to; `primary` is the one the form, plots and camera show.

export class Selection {
  constructor(changed) {
    this.changed = changed;  // (primaryChanged, fromView) => void
    this.ids = new Set();
    this.primary = null;
    this.cleared = false;    // the operator emptied the selection: nothing is picked for them
    this.live = () => [];    // ids of the live drones, in table order (set by the page)
  }

  has(id) { return this.ids.has(id); }

  get list() { return [...this.ids].sort((a, b) => a - b); }

  click(id, additive) {
    if (additive) this.toggle(id);
    else this.only(id);
  }

  only(id, fromView = false) {
    const same = this.primary === id && this.ids.size === 1 && this.ids.has(id);
    if (same) return;
    this.ids = new Set(id === null ? [] : [id]);
    this.cleared = false;
    this.set(id, fromView);
  }

  toggle(id) {
    if (this.ids.has(id)) {
      this.ids.delete(id);
      this.cleared = this.ids.size === 0;
      this.set(this.primary === id ? this.list[0] ?? null : this.primary, false);
    } else {
      this.ids.add(id);
      this.cleared = false;
      this.set(id, false);
    }
  }

  all(on) {
    this.ids = new Set(on ? this.live() : []);
    this.cleared = this.ids.size === 0;
    this.set(this.ids.has(this.primary) ? this.primary : this.list[0] ?? null, false);
  }

  // Drop drones that left the fleet; true if anything changed.
  prune(known) {
    let dropped = false;
    for (const id of this.ids) {
      if (!known.has(id)) { this.ids.delete(id); dropped = true; }
    }
    if (this.primary !== null && !known.has(this.primary)) {
      this.set(this.list[0] ?? null, false);
      return true;
    }
    if (dropped) this.changed(false, false);
    return dropped;
  }

  set(primary, fromView) {
    const moved = primary !== this.primary;
    this.primary = primary;
    this.changed(moved, fromView);
  }
}
