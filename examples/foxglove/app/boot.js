// Starts Foxglove Studio 1.48 from @foxglove/studio-base's prebuilt bundle,
// as its own web front end (packages/studio-web) does: the App component with
// the web data sources, an app configuration and a layout storage. Both are
// kept in memory here: every page load starts from a clean app.
"use strict";
(function () {
  const h = React.createElement;

  class MemoryAppConfiguration {
    constructor(defaults) { this.values = new Map(Object.entries(defaults)); this.listeners = new Map(); }
    get(key) { return this.values.get(key); }
    async set(key, value) {
      this.values.set(key, value);
      for (const cb of this.listeners.get(key) || []) cb(value);
    }
    addChangeListener(key, cb) {
      if (!this.listeners.has(key)) this.listeners.set(key, new Set());
      this.listeners.get(key).add(cb);
    }
    removeChangeListener(key, cb) { this.listeners.get(key)?.delete(cb); }
  }

  class MemoryLayoutStorage {
    constructor() { this.byNs = new Map(); }
    ns(namespace) {
      if (!this.byNs.has(namespace)) this.byNs.set(namespace, new Map());
      return this.byNs.get(namespace);
    }
    async list(namespace) { return [...this.ns(namespace).values()]; }
    async get(namespace, id) { return this.ns(namespace).get(id); }
    async put(namespace, layout) { this.ns(namespace).set(layout.id, layout); return layout; }
    async delete(namespace, id) { this.ns(namespace).delete(id); }
    async importLayouts({ fromNamespace, toNamespace }) {
      for (const l of await this.list(fromNamespace)) await this.put(toNamespace, l);
    }
  }

  const appConfiguration = new MemoryAppConfiguration({
    [AppSetting.LAUNCH_PREFERENCE]: "web",
    [AppSetting.HIDE_SIGN_IN_PROMPT]: true,
    [AppSetting.TELEMETRY_ENABLED]: false,
    [AppSetting.CRASH_REPORTING_ENABLED]: false,
    [AppSetting.UPDATES_ENABLED]: false,
    [AppSetting.SHOW_OPEN_DIALOG_ON_STARTUP]: false,
    [AppSetting.COLOR_SCHEME]: "light",
    [AppSetting.TIMEZONE]: "UTC",
  });
  const dataSources = [
    new McapLocalDataSourceFactory(),
    new RemoteDataSourceFactory(),
    new FoxgloveWebSocketDataSourceFactory(),
  ];

  initI18n().then(() => {
    ReactDOM.render(
      h(App, {
        deepLinks: [window.location.href],
        appConfiguration,
        dataSources,
        layoutStorage: new MemoryLayoutStorage(),
        extensionLoaders: [],
        enableGlobalCss: true,
      }),
      document.getElementById("root"),
    );
  });
})();
